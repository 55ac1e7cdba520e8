"""A small stereo recording as DV software writes it: AEDAT4 from dv-processing with serial camera names."""

import numpy as np
import pytest

from hybridstereo.geometry import StereoCalibration
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

LEFT, RIGHT = "DAVIS346_00000499", "DAVIS346_00000500"
LABELS_US = (100_000, 150_000, 200_000, 250_000, 300_000)
F_MOD_HZ = 60.0


@pytest.fixture(scope="session")
def dv_recording(tmp_path_factory):
    """(folder, left, right, gt): 0.32 s of blinking dots on a slanted plane, as AEDAT4 + DV calibration JSON,
    and the same events as a sequence folder with labels (for ``eval``)."""
    pytest.importorskip("dv_processing")
    from hybridstereo.io.aedat4 import Aedat4Writer
    from hybridstereo.io.dataset import SequenceWriter

    root = tmp_path_factory.mktemp("dvrec")
    disp = slanted_plane_disparity(260, 346, d0=10.0, dx=0.02, dy=0.0)
    left, right, gt = blinking_dot_pair(disp, duration_us=320_000, f_mod_hz=F_MOD_HZ, dot_density=0.03, rng=3)
    with Aedat4Writer(root / "stereo.aedat4", {LEFT: (346, 260), RIGHT: (346, 260)}, backend="dv",
                      t_offset_us=1_700_000_000_000_000) as w:
        w.append_events(LEFT, left)
        w.append_events(RIGHT, right)
    calibration = StereoCalibration.ideal(346, 260, focal_px=340.0, baseline_m=0.06)
    calibration.to_dv_calibration(root / "calibration.json", names=(LEFT, RIGHT))
    with SequenceWriter(root / "seq", width=346, height=260) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        for t in LABELS_US:
            w.add_disparity(t, np.where(np.isfinite(gt), gt, np.nan).astype(np.float32))
        w.set_meta({"projector_frequency_hz": F_MOD_HZ})
    return root, left, right, gt
