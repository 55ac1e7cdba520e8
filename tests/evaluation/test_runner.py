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
    assert tuple(table[0]) == CSV_COLUMNS and len(table) == 4
    from hybridstereo import cpu_info

    assert {r["cpu"] for r in table} == {cpu_info().model} and {r["precision"] for r in table} == {""}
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
