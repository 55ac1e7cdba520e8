"""`hybridstereo demo` runs end to end and its numbers come from real matching."""

import json

from hybridstereo.cli import main


def test_demo_writes_report_and_recovers_disparity(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--seed", "3"]) == 0
    for name in ("report.md", "metrics.json", "representations.png", "disparity.png"):
        assert (out / name).stat().st_size > 0
    metrics = json.loads((out / "metrics.json").read_text())
    census = metrics["census_sgm"]
    assert census["epe"] < 0.5 and census["density"] > 0.8
