"""`hybridstereo demo` runs end to end on simulated data and its numbers come from real matching."""

import json

from hybridstereo.cli import main


def test_demo_writes_report_and_recovers_disparity(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--duration", "0.15", "--seed", "1"]) == 0
    for name in ("report.md", "results.md", "results.csv", "metrics.json", "representations.png"):
        assert (out / name).stat().st_size > 0
    assert list((out / "figures").glob("*.png"))
    metrics = json.loads((out / "metrics.json").read_text())
    for method in ("census", "census_pattern"):
        lit = metrics[f"test/indoor_slow_normal_proj-on_s1:{method}"]
        dark = metrics[f"test/indoor_slow_normal_proj-off_s1:{method}"]
        assert lit["epe"] < 1.0 and lit["density"] > 0.2, (method, lit)
        assert lit["density"] > 5 * dark["density"], (method, lit, dark)  # the projector makes the answers
    assert "### Overall" in (out / "report.md").read_text()
