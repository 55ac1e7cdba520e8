"""The paper's dataset layout: events, depth -> disparity with the published f·B, split lists, padding."""

import numpy as np
import pytest
import torch

from hybridstereo import EventStream, ShapeError
from hybridstereo.io import RecordingError
from hybridstereo.io.paper import (REAL, SIM, PaperDataset, pad_to_network, paper_depth_to_disparity,
                                   read_paper_events, read_split_list, unpad, write_paper_sample)


def test_published_constants_known_answers():
    depth_mm = np.array([[1000.0, 0.05, 0.0], [2023.9, 0.06, np.nan]])
    d = paper_depth_to_disparity(depth_mm, "real")
    assert d.dtype == np.float32
    np.testing.assert_allclose(d[0, 0], 340.608 * 59.428 / 1000.0, rtol=1e-6)  # 20.24 px at 1 m
    assert np.isnan(d[0, 1]) and np.isnan(d[0, 2]) and np.isnan(d[1, 2])  # depth <= 0.05 invalid
    np.testing.assert_allclose(d[1, 0], 10.0016, rtol=1e-4)
    depth_m = np.array([[0.5, 0.0]])
    s = paper_depth_to_disparity(depth_m, "sim")
    np.testing.assert_allclose(s[0, 0], 638.06 * 0.049938 / 0.5, rtol=1e-6)
    assert np.isnan(s[0, 1])
    assert (REAL.width, REAL.height, SIM.width, SIM.height) == (346, 260, 640, 480)


def test_padding_top_and_right():
    img = np.arange(260 * 346, dtype=np.float32).reshape(260, 346)
    before = img.copy()
    p = pad_to_network(img)
    assert p.shape == (272, 352) and p.dtype == np.float32
    assert (p[:12] == 0).all() and (p[:, 346:] == 0).all()
    np.testing.assert_array_equal(p[12:, :346], img)
    np.testing.assert_array_equal(unpad(p, img.shape), img)
    np.testing.assert_array_equal(img, before)
    batch = np.ones((2, 3, 260, 346), np.uint8)
    pb = pad_to_network(batch)
    assert pb.shape == (2, 3, 272, 352) and pb.dtype == np.uint8 and pb[:, :, :12].sum() == 0
    gt = pad_to_network(np.full((260, 346), 5.0, np.float32), fill=np.nan)
    assert np.isnan(gt[0, 0]) and gt[12, 0] == 5
    t = torch.ones(1, 3, 260, 346)
    pt = pad_to_network(t)
    assert isinstance(pt, torch.Tensor) and pt.shape == (1, 3, 272, 352)
    np.testing.assert_array_equal(pt.numpy(), pad_to_network(t.numpy()))
    assert torch.equal(unpad(pt, (260, 346)), t)
    with pytest.raises(ShapeError, match="larger"):
        pad_to_network(np.zeros((300, 346)))


def make_layout(root, rng, n=3):
    seq = root / "test" / "seq_07"
    streams = []
    for k in range(n):
        m = int(rng.integers(50, 200))
        left = EventStream.from_arrays(x=rng.integers(0, 346, m), y=rng.integers(0, 260, m), t=np.zeros(m, int),
                                       p=rng.integers(0, 2, m), width=346, height=260)
        right = left[: m // 2]
        depth = rng.uniform(300, 3000, (260, 346))
        depth[:10] = 0
        write_paper_sample(seq, str(k), left, right, depth)
        streams.append((left, right, depth))
    return streams


def test_folders_and_split_list(tmp_path, rng):
    streams = make_layout(tmp_path, rng)
    ds = PaperDataset.from_folders(tmp_path, "test", "real")
    assert len(ds) == 3
    for k, sample in enumerate(ds):
        left, right, depth = streams[k]
        assert sample["left"].equals(left) and sample["right"].equals(right)
        np.testing.assert_array_equal(sample["disparity"], paper_depth_to_disparity(depth, "real"))
        assert np.isnan(sample["disparity"][:10]).all()
    lst = tmp_path / "test_event_npys.txt"
    lst.write_text("".join(f"{a} {b} {c}\n" for a, b, c in ds.samples))
    assert read_split_list(lst) == ds.samples
    ds2 = PaperDataset.from_split_list(tmp_path, lst, "real")
    assert ds2[1]["left"].equals(streams[1][0])
    (tmp_path / "bad.txt").write_text("a b c d\n")
    with pytest.raises(RecordingError, match="line 1"):
        read_split_list(tmp_path / "bad.txt")


def test_original_xyp_files_and_errors(tmp_path):
    arr = np.zeros(3, dtype=[("x", "<i8"), ("y", "<i8"), ("p", "<i8")])
    arr["x"], arr["y"], arr["p"] = [1, 345, 2], [0, 259, 4], [1, -1, 1]
    np.save(tmp_path / "e.npy", arr)
    s = read_paper_events(tmp_path / "e.npy", "real")
    np.testing.assert_array_equal(s.p, [1, 0, 1])
    assert (s.t == 0).all() and s.shape == (260, 346)
    arr["x"][1] = 400
    np.save(tmp_path / "f.npy", arr)
    with pytest.raises(RecordingError, match="f.npy.*'x' has value 400"):
        read_paper_events(tmp_path / "f.npy", "real")
    assert read_paper_events(tmp_path / "f.npy", "sim").width == 640
    np.save(tmp_path / "o.npy", np.array([{"x": 1}], dtype=object))
    with pytest.raises(RecordingError, match="allow_pickle"):
        read_paper_events(tmp_path / "o.npy")
    with pytest.raises(RecordingError, match="variant"):
        read_paper_events(tmp_path / "e.npy", "kitti")
