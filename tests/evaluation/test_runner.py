"""The evaluation harness scores methods exactly, resumes, and writes the tables."""

import csv

import numpy as np
import pytest

from hybridstereo.evaluation import CSV_COLUMNS, EvalSettings, find_sequences, run_evaluation, write_reports
from hybridstereo.io import RecordingError
from hybridstereo.io.dataset import SequenceWriter
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


class OffsetOracle:
    """Answers gt + offset on the left half of the image, NaN on the right half."""

    num_bins = 1
    parameters = None
    device = "cpu"

    def __init__(self, name, offset):
        self.name, self.offset, self.calls = name, offset, 0

    def predict(self, recording, t_us, window_us):
        self.calls += 1
        i = int(np.searchsorted(recording.label_times_us, t_us))
        pred = recording.disparity(i) + self.offset
        pred[:, pred.shape[1] // 2:] = np.nan
        return pred


def _write_sequence(path, meta, seed):
    disp = slanted_plane_disparity(40, 60, d0=5.0, dx=0.05, dy=0.0)
    left, right, gt = blinking_dot_pair(disp, duration_us=200_000, rng=seed)
    with SequenceWriter(path, width=60, height=40) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        for t in (50_000, 100_000, 150_000, 200_000):
            w.add_disparity(t, disp)
        w.set_meta(meta)


@pytest.fixture
def dataset(tmp_path):
    _write_sequence(tmp_path / "test" / "seq_a", {"light": "normal"}, 1)
    _write_sequence(tmp_path / "test" / "seq_b", {"light": "low"}, 2)
    return tmp_path


def test_scores_known_offsets_and_resumes(dataset, tmp_path):
    sequences = find_sequences(dataset, split="test")
    assert [name for name, _, _ in sequences] == ["test/seq_a", "test/seq_b"]
    methods = [OffsetOracle("exact", 0.0), OffsetOracle("off_by_2", 2.0)]
    out = tmp_path / "out"
    rows = run_evaluation(sequences, methods, out, EvalSettings(warmup=0))
    by = {(r["sequence"], r["method"]): r for r in rows}
    exact, off = by[("test/seq_a", "exact")], by[("test/seq_a", "off_by_2")]
    assert exact["epe"] == 0.0 and exact["d1"] == 0.0
    assert off["epe"] == pytest.approx(2.0) and off["bad1"] == 1.0 and off["bad3"] == 0.0
    assert 0.45 < exact["density"] < 0.55  # left half answered
    assert exact["n_frames"] == 4 and exact["window_us"] == 50_000
    calls = [m.calls for m in methods]
    rerun = run_evaluation(sequences, methods, out, EvalSettings(warmup=0))
    assert [m.calls for m in methods] == calls  # finished pairs are read back, not recomputed
    assert [r["epe"] for r in rerun] == [r["epe"] for r in rows]

    csv_path, md_path = write_reports(rows, out, device="cpu", threads=1, max_disp=192)
    with open(csv_path) as fh:
        table = list(csv.DictReader(fh))
    assert tuple(table[0]) == CSV_COLUMNS and len(table) == 6  # 2 sequences × (2 methods + the floor)
    from hybridstereo import cpu_info

    assert {r["cpu"] for r in table} == {cpu_info().model} and {r["precision"] for r in table} == {""}
    assert {r["method"] for r in table} == {"exact", "off_by_2", "floor"}
    text = md_path.read_text()
    assert f"CPU: {cpu_info().describe()}" in text
    assert "### By light" in text and "### Per sequence" in text and "off_by_2" in text


def test_max_labels_and_empty_folder(dataset, tmp_path):
    rows = run_evaluation(find_sequences(dataset / "test" / "seq_a"), [OffsetOracle("exact", 0.0)],
                          tmp_path / "o", EvalSettings(max_labels=2, warmup=0))
    assert rows[0]["n_frames"] == 2
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecordingError, match="no sequence found"):
        find_sequences(tmp_path / "empty")


class HalfWidthOracle(OffsetOracle):
    """gt + offset on the columns [0, cut), NaN elsewhere (a semi-dense 'reference')."""

    def __init__(self, name, offset, cut):
        super().__init__(name, offset)
        self.cut = cut

    def predict(self, recording, t_us, window_us):
        i = int(np.searchsorted(recording.label_times_us, t_us))
        pred = recording.disparity(i) + self.offset
        pred[:, self.cut:] = np.nan
        return pred


class DenseOffset(OffsetOracle):
    def predict(self, recording, t_us, window_us):
        i = int(np.searchsorted(recording.label_times_us, t_us))
        return recording.disparity(i) + self.offset


def test_fair_protocol_views_and_floor(dataset, tmp_path):
    """Known answers: the reference answers columns < 20 exactly; a dense method is 1 px off
    everywhere; the floor is the median of the slanted plane (d = 5 + 0.05·x on 60 columns)."""
    sequences = find_sequences(dataset / "test" / "seq_a")
    reference = HalfWidthOracle("census_pattern", 0.0, cut=20)
    dense = DenseOffset("network", 1.0)
    late = HalfWidthOracle("late", 0.5, cut=40)
    late.num_bins = 2  # needs 2 bins of history: every method is then scored on the labels it can do
    rows = run_evaluation(sequences, [dense, late, reference], tmp_path / "o", EvalSettings(warmup=0))
    by = {r["method"]: r for r in rows}
    assert [r["method"] for r in rows] == ["census_pattern", "network", "late", "floor"]  # reference first
    assert {r["n_frames"] for r in rows} == {3}  # labels 100, 150, 200 ms: all have 2 bins of history
    ref, net, floor = by["census_pattern"], by["network"], by["floor"]
    assert ref["epe"] == 0.0 and ref["density"] == pytest.approx(20 / 60)
    # filled with column 19 (gt stored as d·256 integers: 1/256 px steps)
    assert ref["views"]["dense"]["epe"] == pytest.approx(np.mean(np.maximum(0, np.arange(60) - 19) * 0.05), abs=2e-3)
    assert ref["views"]["common"]["density"] == 1.0 and ref["views"]["common"]["epe"] == 0.0
    assert net["epe"] == pytest.approx(1.0) and net["views"]["common"]["epe"] == pytest.approx(1.0)
    assert net["views"]["common"]["density"] == 1.0 and net["views"]["dense"]["epe"] == pytest.approx(1.0)
    assert by["late"]["views"]["common"]["epe"] == pytest.approx(0.5)
    gt = 5.0 + 0.05 * np.arange(60)
    assert floor["epe"] == pytest.approx(np.mean(np.abs(gt - np.median(gt))), abs=2e-3)
    assert floor["views"]["common"]["epe"] == pytest.approx(np.mean(np.abs(gt[:20] - np.median(gt))), abs=2e-3)
    # resumed: the reference's masks come back from disk, so the common view is the same
    again = run_evaluation(sequences, [DenseOffset("other", 2.0), reference], tmp_path / "o", EvalSettings(warmup=0))
    other = {r["method"]: r for r in again}["other"]
    assert other["views"]["common"]["epe"] == pytest.approx(2.0) and other["views"]["common"]["density"] == 1.0
    _, md_path = write_reports(rows, tmp_path / "o", device="cpu", threads=1, max_disp=192)
    text = md_path.read_text()
    assert "every method on the pixels census_pattern answered" in text and "Overall: dense" in text
    assert "| network | 1.000 |" in text and "census_pattern (filled)" in text
    # 1 px everywhere is worse than the floor's 0.75 px on this gentle slope: flagged; "late" (0.5 px on
    # 2/3 of the columns, nearest-filled beyond) beats it by 0.75 / its dense EPE
    lines = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in text.splitlines()
             if line.startswith("| seq_a |")}
    assert lines[("seq_a", "network")].endswith("**below floor** |")
    late_dense = by["late"]["views"]["dense"]["epe"]
    assert lines[("seq_a", "late")].endswith(f"{floor['views']['dense']['epe'] / late_dense:.2f}× |")


def test_a_method_below_the_floor_is_flagged_and_empty_answers_print_dashes(dataset, tmp_path):
    class Nothing(OffsetOracle):
        def predict(self, recording, t_us, window_us):
            return np.full((40, 60), np.nan, dtype=np.float32)

    rows = run_evaluation(find_sequences(dataset / "test" / "seq_a"), [DenseOffset("bad", 20.0), Nothing("none", 0)],
                          tmp_path / "o", EvalSettings(warmup=0))
    _, md_path = write_reports(rows, tmp_path / "o", device="cpu", threads=1, max_disp=192)
    text = md_path.read_text()
    assert "| bad | 20.000 |" in text and "**below floor**" in text
    assert "| none | – | – | – | – | – | – | 0.000 |" in text
