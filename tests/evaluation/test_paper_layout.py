"""`hybridstereo eval` on a folder in the paper's own layout (per-sample .npy events, depth .npy)."""

import csv

import numpy as np
import pytest

from hybridstereo.cli import main
from hybridstereo.evaluation import find_sequences
from hybridstereo.evaluation._datasets import PAPER_PERIOD_US, PaperSequence
from hybridstereo.io import RecordingError
from hybridstereo.io.paper import REAL, write_paper_sample
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

DISP = slanted_plane_disparity(REAL.height, REAL.width, d0=8.0, dx=0.02, dy=0.0)  # 8 … 14.9 px
DEPTH_MM = (REAL.focal_px * REAL.baseline / DISP).astype(np.float32)  # the published f·B, depth in mm


def _write_xyp(folder, name, left, right):
    """One sample as the public dataset has it: fields x, y, p only (no timestamps)."""
    for sub, s in (("left_event_npys_corrected", left), ("right_event_npys_corrected", right)):
        (folder / sub).mkdir(parents=True, exist_ok=True)
        arr = np.empty(len(s), dtype=[("x", "<u2"), ("y", "<u2"), ("p", "u1")])
        arr["x"], arr["y"], arr["p"] = s.x, s.y, s.p
        np.save(folder / sub / f"{name}.npy", arr)
    (folder / "depth_npys_corrected").mkdir(parents=True, exist_ok=True)
    depth = DEPTH_MM.copy()
    depth[:10] = 0.0  # invalid depth (≤ 0.05) → no ground truth there
    np.save(folder / "depth_npys_corrected" / f"{name}.npy", depth)


@pytest.fixture(scope="module")
def paper_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("paper")
    for k in range(3):  # sequence "a": x, y, p files; natural order 0, 1, 2 … (file "10" would sort last)
        left, right, _ = blinking_dot_pair(DISP, duration_us=34_000, dot_density=0.3, rng=k)
        _write_xyp(root / "test" / "a", str(k), left, right)
    for k in range(2):  # sequence "b": written with timestamps by write_paper_sample
        left, right, _ = blinking_dot_pair(DISP, duration_us=34_000, dot_density=0.3, rng=10 + k)
        write_paper_sample(root / "test" / "b", str(k), left, right, depth=DEPTH_MM)
    left, right, _ = blinking_dot_pair(DISP, duration_us=34_000, dot_density=0.3, rng=20)
    write_paper_sample(root / "train" / "c", "0", left, right, depth=DEPTH_MM)
    return root


def test_find_sequences_recognises_the_paper_layout(paper_root):
    found = find_sequences(paper_root, split="test")
    assert [name for name, _, _ in found] == ["test/a", "test/b"]
    assert found[0][1] == {"dataset": "paper", "variant": "real"}
    seq = found[0][2]()
    assert isinstance(seq, PaperSequence) and len(seq) == 3
    period = PAPER_PERIOD_US["real"]
    assert list(seq.label_times_us) == [period, 2 * period, 3 * period]
    gt = seq.disparity(1)
    assert gt.shape == (260, 346) and np.isnan(gt[:10]).all()
    np.testing.assert_allclose(gt[10:], DISP[10:], rtol=1e-5)
    # sample k is the bin [k·P, (k+1)·P): reading one bin gives exactly that sample's events
    one = seq.events("left", period, 2 * period)
    raw = np.load(paper_root / "test" / "a" / "left_event_npys_corrected" / "1.npy")
    assert len(one) == raw.size and one.shape == (260, 346)
    assert len(seq.events("left", 0, 3 * period)) == sum(
        np.load(paper_root / "test" / "a" / "left_event_npys_corrected" / f"{k}.npy").size for k in range(3))
    timed = find_sequences(paper_root, split="test")[1][2]()
    ev = timed.events("right", 0, period)
    assert ev.t.min() >= 0 and ev.t.max() < period and np.ptp(ev.t) > 10_000  # own timestamps kept in the bin
    assert [n for n, _, _ in find_sequences(paper_root / "test" / "a")] == ["a"]  # one sequence folder


def test_split_list_and_variant_errors(paper_root, tmp_path):
    lines = [f"test/b/left_event_npys_corrected/{k}.npy test/b/right_event_npys_corrected/{k}.npy "
             f"test/b/depth_npys_corrected/{k}.npy" for k in (1, 0)]
    (paper_root / "val_event_npys.txt").write_text("\n".join(lines) + "\n")
    try:
        found = find_sequences(paper_root, split="val")
        assert [n for n, _, _ in found] == ["test/b"]
        seq = found[0][2]()
        assert len(seq) == 2  # in the listed order: sample 1, then 0
        raw = np.load(paper_root / "test" / "b" / "left_event_npys_corrected" / "1.npy")
        assert len(seq.events("left", 0, PAPER_PERIOD_US["real"])) == raw.size
    finally:
        (paper_root / "val_event_npys.txt").unlink()
    odd = tmp_path / "odd"
    left, right, _ = blinking_dot_pair(np.full((20, 30), 3.0, np.float32), duration_us=10_000, rng=0)
    write_paper_sample(odd / "s", "0", left, right, depth=np.ones((20, 30), np.float32))
    with pytest.raises(RecordingError, match="pass paper_variant"):
        find_sequences(odd)
    with pytest.raises(RecordingError, match="left_event_npys_corrected"):
        find_sequences(tmp_path / "odd" / "s" / "left_event_npys_corrected")


def test_eval_cli_on_the_paper_layout(paper_root, tmp_path):
    out = tmp_path / "eval"
    assert main(["eval", "--data", str(paper_root), "--methods", "sgbm,census", "--out", str(out),
                 "--max-disp", "32", "--figures", "0"]) == 0
    with open(out / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["sequence"], r["method"]) for r in rows} == {(s, m) for s in ("test/a", "test/b")
                                                            for m in ("sgbm", "census", "floor")}
    for r in (r for r in rows if r["method"] != "floor"):  # census on a known-disparity plane recovers it
        assert float(r["density"]) > 0.2 and float(r["ms"]) > 0
        limit = 0.5 if r["method"] == "census" else 1.0
        assert float(r["epe"]) < limit and float(r["d1"]) < 0.05, r
    census = [r for r in rows if r["method"] == "census"]
    assert all(int(r["n_frames"]) == n for r, n in zip(sorted(census, key=lambda r: r["sequence"]), (3, 2)))
    report = (out / "results.md").read_text()
    assert "### Overall" in report and "test/a" in report
    assert (out / "figures" / "test__a__000000.png").stat().st_size > 0
