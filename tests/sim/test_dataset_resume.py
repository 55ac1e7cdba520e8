"""Issue 14: a simulated dataset folder never mixes two plans; killed writers leave nothing behind."""

import json

import pytest

from hybridstereo.sim import DatasetPlan, RigSettings, SimulationError, simulate_dataset


def _plan(**kw):
    rig = RigSettings(width=48, height=36, focal_px=340.608 * 48 / 346)
    return DatasetPlan(**{"n_train": 1, "n_val": 0, "n_test": 0, "duration_s": 0.05, "seed": 3,
                          "real_pair_in_test": False, "rig": rig, **kw})


def test_rerun_with_another_plan_is_refused_and_changes_nothing(tmp_path):
    assert len(simulate_dataset(tmp_path, _plan(), workers=1, progress=False)) == 1
    before = (tmp_path / "dataset.json").read_text()
    with pytest.raises(SimulationError, match=r"another plan \(duration_s: 0.05 there, 0.1 now\)"):
        simulate_dataset(tmp_path, _plan(duration_s=0.1), workers=1, progress=False)
    assert (tmp_path / "dataset.json").read_text() == before
    assert json.loads(before)["plan"]["duration_s"] == 0.05
    assert simulate_dataset(tmp_path, _plan(), workers=1, progress=False) == []  # the same plan resumes


def test_stale_partial_sequence_of_a_killed_run_is_removed(tmp_path):
    plan = _plan()
    (split, name, _), = plan.jobs()
    (tmp_path / split).mkdir()
    stale = tmp_path / split / f".{name}.partial-999999999-0000abcd"  # no such process
    (stale / "events" / "left").mkdir(parents=True)
    simulate_dataset(tmp_path, plan, workers=1, progress=False)
    assert sorted(p.name for p in (tmp_path / split).iterdir()) == [name]
