"""Issue 14 reports: metadata written by other tools (nested values) never breaks the tables."""

import csv

import numpy as np

from hybridstereo.evaluation import EvalSettings, find_sequences, run_evaluation, write_reports
from hybridstereo.io.dataset import SequenceWriter
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


class Oracle:
    name, num_bins, parameters, device = "oracle", 1, None, "cpu"

    def predict(self, recording, t_us, window_us):
        return recording.disparity(int(np.searchsorted(recording.label_times_us, t_us)))


def test_nested_and_odd_meta_values_are_left_out_of_the_grouping(tmp_path):
    disp = slanted_plane_disparity(40, 60, d0=5.0, dx=0.05, dy=0.0)
    metas = [{"projector": {"model": "X1", "frequency_hz": 60}, "light": "low", "motion": [1, 2]},
             {"projector": {"model": "X2"}, "light": "normal", "motion": float("nan")},
             {"projector": "dots", "light": "normal", "motion": None}]
    for k, meta in enumerate(metas):
        left, right, _ = blinking_dot_pair(disp, duration_us=100_000, rng=k)
        with SequenceWriter(tmp_path / "test" / f"seq_{k}", width=60, height=40) as w:
            w.append_events("left", left)
            w.append_events("right", right)
            w.add_disparity(50_000, disp)
            w.set_meta(meta)
    out = tmp_path / "out"
    rows = run_evaluation(find_sequences(tmp_path, split="test"), [Oracle()], out, EvalSettings(warmup=0, window_us=50_000))
    csv_path, md_path = write_reports(rows, out, device="cpu", threads=1, max_disp=192)
    text = md_path.read_text()
    assert "### By light" in text and "| low | oracle |" in text
    assert "### By projector" not in text  # one plain value ("dots") only: no table
    assert "### By motion" not in text
    with open(csv_path) as fh:
        assert len(list(csv.DictReader(fh))) == 6  # 3 sequences × (oracle + the floor)
    assert sorted(p.name for p in out.iterdir()) == ["partial", "results.csv", "results.md"]  # no temporary left
