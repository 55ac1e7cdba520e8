"""One sensor-size rule everywhere (issue 18): a name ending in ``size`` is (W, H), ``shape`` is (H, W)."""

import numpy as np

from hybridstereo import DAVIS346_SIZE, EventStream
from hybridstereo.geometry import EventRectifier, StereoCalibration
from hybridstereo.io import open as open_recording
from hybridstereo.io.paper import NETWORK_SIZE, pad_to_network
from hybridstereo.io.text import write_npz

W, H = 346, 260  # not square: a swapped pair would show


def test_sizes_are_width_height_and_shapes_height_width(tmp_path):
    assert DAVIS346_SIZE == (W, H)
    s = EventStream.from_arrays(x=[W - 1], y=[H - 1], t=[0], p=[1], sensor_size=DAVIS346_SIZE)
    assert s.sensor_size == (W, H) and s.shape == (H, W) and (s.width, s.height) == (W, H)
    write_npz(tmp_path / "r.npz", {"left": s})
    with open_recording(tmp_path / "r.npz") as rec:
        assert rec.sensor_size == (W, H)
    calib = StereoCalibration.ideal(W, H)
    assert calib.size == (W, H) and calib.shape == (H, W)
    assert EventRectifier(calib).output_size == (W, H)
    assert pad_to_network(np.zeros((H, W))).shape == (NETWORK_SIZE[1], NETWORK_SIZE[0])  # size (W, H) → shape (H, W)
