"""Writing sequences (atomic, DSEC-like), the split dataset (resumable), the CLI and the real stereo pair."""

import json

import numpy as np
import pytest

from hybridstereo.cli import main
from hybridstereo.io.dataset import open_sequence
from hybridstereo.sim import (DatasetPlan, RigSettings, SimulationError, SimulationSettings, Simulator, motorcycle_settings,
                              simulate_dataset, simulate_sequence, stereo_pair_source, write_sequence)


def test_written_sequence_reads_back_equal_to_the_in_memory_run(tmp_path, small_rig):
    s = SimulationSettings.from_preset("indoor", duration_s=0.1, seed=1, rig=small_rig)
    stats = write_sequence(s, tmp_path / "seq", chunk_us=25_000)
    mem = simulate_sequence(s)
    seq = open_sequence(tmp_path / "seq")
    assert seq.events("left").equals(mem.left) and seq.events("right").equals(mem.right)
    np.testing.assert_array_equal(seq.label_times_us, mem.label_times_us)
    d = seq.disparity(0)
    ok = np.isfinite(mem.disparity[0])
    np.testing.assert_array_equal(np.isfinite(d), ok)
    np.testing.assert_allclose(d[ok], mem.disparity[0][ok], atol=1 / 512)
    meta = json.loads((tmp_path / "seq" / "meta.json").read_text())
    assert meta["preset"] == "indoor" and meta["seed"] == 1 and meta["projector"] == "on"
    assert meta["light"] == "normal" and meta["projector_frequency_hz"] == 60.0
    speeds = meta["scene"]["camera_motion"]["velocity_mps"]
    assert abs(np.linalg.norm(speeds) - 0.06) < 1e-9   # "slow": the rig moves at 6 cm/s
    assert any(any(o["velocity_mps"]) for o in meta["scene"]["objects"])
    assert stats["left_events"] == len(mem.left)
    assert (tmp_path / "seq" / "calibration" / "cam_to_cam.yaml").is_file()


def test_an_interrupted_write_leaves_nothing(tmp_path, small_rig, monkeypatch):
    s = SimulationSettings.from_preset("static", duration_s=0.1, rig=small_rig)
    calls = {"n": 0}
    original = Simulator.run

    def failing(self, until_us):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return original(self, until_us)

    monkeypatch.setattr(Simulator, "run", failing)
    with pytest.raises(KeyboardInterrupt):
        write_sequence(s, tmp_path / "seq", chunk_us=25_000)
    assert list(tmp_path.iterdir()) == []


def test_dataset_splits_are_fixed_by_seed_and_resume(tmp_path):
    rig = RigSettings(width=48, height=36, focal_px=340.608 * 48 / 346)
    plan = DatasetPlan(n_train=2, n_val=1, n_test=0, duration_s=0.05, seed=3, real_pair_in_test=False, rig=rig)
    assert [j[:2] for j in plan.jobs()] == [j[:2] for j in DatasetPlan(**{**plan.__dict__}).jobs()]
    first = simulate_dataset(tmp_path, plan, workers=1, progress=False)
    assert len(first) == 3
    assert sorted(p.parent.name for p in tmp_path.glob("*/*") if p.is_dir()) == ["train", "train", "val"]
    for seq_dir in first:
        seq = open_sequence(seq_dir)
        assert len(seq) == 1 and seq.meta["split"] in ("train", "val")
    assert simulate_dataset(tmp_path, plan, workers=1, progress=False) == []  # resumed: nothing left to do
    manifest = json.loads((tmp_path / "dataset.json").read_text())
    assert len(manifest["splits"]["train"]) == 2


def test_dataset_writes_one_split_as_a_full_write_would(tmp_path):
    rig = RigSettings(width=48, height=36, focal_px=340.608 * 48 / 346)
    plan = DatasetPlan(n_train=2, n_val=1, n_test=0, duration_s=0.05, seed=3, real_pair_in_test=False, rig=rig)
    (val_only,) = simulate_dataset(tmp_path / "part", plan, workers=1, progress=False, splits=("val",))
    assert [p.parent.name for p in (tmp_path / "part").glob("*/*") if p.is_dir()] == ["val"]
    full = simulate_dataset(tmp_path / "full", plan, workers=1, progress=False)
    (full_val,) = [d for d in full if "/val/" in d]
    a, b = open_sequence(val_only), open_sequence(full_val)
    same = lambda meta: {k: v for k, v in meta.items() if k != "stats"}  # noqa: E731 (stats hold wall times)
    assert same(a.meta) == same(b.meta) and np.array_equal(a.events("left").t, b.events("left").t)
    assert len(simulate_dataset(tmp_path / "part", plan, workers=1, progress=False)) == 2  # the rest completes it
    with pytest.raises(SimulationError, match="splits"):
        simulate_dataset(tmp_path / "part", plan, workers=1, progress=False, splits=("tset",))


def test_cli_simulate_writes_one_sequence_folder(tmp_path, capsys):
    rc = main(["simulate", "--preset", "static", "--duration", "0.05", "--out", str(tmp_path), "--seed", "4",
               "--projector", "off", "--light", "low"])
    assert rc == 0
    (seq_dir,) = list(tmp_path.iterdir())
    assert seq_dir.name == "static_static_low_proj-off_s4"
    seq = open_sequence(seq_dir)
    assert seq.sensor_size == (346, 260) and len(seq) == 1
    assert seq.meta["projector"] == "off" and seq.meta["light"] == "low"
    assert "Mev/s" in capsys.readouterr().out


def test_cli_simulate_lens_distortion_reaches_the_calibration(tmp_path):
    from hybridstereo.geometry import StereoCalibration

    rc = main(["simulate", "--preset", "static", "--duration", "0.05", "--out", str(tmp_path), "--seed", "4",
               "--distortion-left", "-0.2", "0.05", "0", "0", "--distortion-right", "-0.1", "0.02", "0.001", "0", "0"])
    assert rc == 0
    (seq_dir,) = list(tmp_path.iterdir())
    calib = StereoCalibration.from_yaml(seq_dir / "calibration" / "cam_to_cam.yaml")
    np.testing.assert_allclose(np.ravel(calib.dist_left)[:5], [-0.2, 0.05, 0, 0, 0])
    np.testing.assert_allclose(np.ravel(calib.dist_right)[:5], [-0.1, 0.02, 0.001, 0, 0])
    assert open_sequence(seq_dir).meta["rectified"] is False


def test_real_stereo_pair_pattern_lands_consistently_in_both_views():
    s = motorcycle_settings(duration_s=0.05, width=160, seed=0)
    src = stereo_pair_source(s)
    smp = src.sample(0.0)
    _, gt = src.ground_truth(0.0)
    yy, xx = np.nonzero(np.isfinite(gt))
    xr = np.rint(xx - gt[yy, xx]).astype(int)
    ok = (xr >= 0) & (xr < s.rig.width)
    # the projector irradiance on the surface is the same seen from either camera (albedo aside)
    left_p = smp.projector[0][yy[ok], xx[ok]] / src._albedo[0][yy[ok], xx[ok]]
    right_p = smp.projector[1][yy[ok], xr[ok]] / src._albedo[1][yy[ok], xr[ok]]
    assert np.mean(np.isclose(left_p, right_p, rtol=1e-5, atol=1e-9)) > 0.95
    r = simulate_sequence(s, source=src)
    assert r.meta["preset"] == "middlebury_motorcycle"
    left = np.zeros(r.left.shape)
    right = np.zeros(r.right.shape)
    np.add.at(left, (r.left.y, r.left.x), 1)
    np.add.at(right, (r.right.y, r.right.x), 1)

    def corr(shift):
        xs = np.rint(xx - gt[yy, xx] + shift).astype(int)
        k = (xs >= 0) & (xs < s.rig.width)
        return np.corrcoef(left[yy[k], xx[k]], right[yy[k], xs[k]])[0, 1]

    assert corr(0) > 0.5 and corr(0) > max(corr(-3), corr(3)) + 0.2
    # the Middlebury pair's disparities lie in 7.2 … 59.9 px at its 741 px width: rendered at 160 px they
    # must scale with the width (±1 px of rasterisation), so a pair rendered at the wrong scale fails
    source_min_disp_px, source_max_disp_px, source_width_px = 7.2, 60.0, 741
    scale = s.rig.width / source_width_px
    print(f"disparity {np.nanmin(r.disparity):.2f} … {np.nanmax(r.disparity):.2f} px, "
          f"expected {source_min_disp_px * scale:.2f} … {source_max_disp_px * scale:.2f}")
    assert source_min_disp_px * scale - 0.5 < np.nanmin(r.disparity)
    assert np.nanmax(r.disparity) < source_max_disp_px * scale + 1


def test_dataset_puts_the_real_pair_in_test_only(tmp_path):
    rig = RigSettings(width=64, height=48, focal_px=340.608 * 64 / 346)
    plan = DatasetPlan(n_train=0, n_val=0, n_test=0, duration_s=0.05, real_pair_in_test=True, rig=rig)
    (seq_dir,) = simulate_dataset(tmp_path, plan, workers=1, progress=False)
    seq = open_sequence(seq_dir)
    assert seq_dir.endswith("test/middlebury_motorcycle_active")
    assert seq.meta["use"] == "test only" and seq.meta["preset"] == "middlebury_motorcycle"
    assert seq.sensor_size == (64, 43) and np.isfinite(seq.disparity(0)).mean() > 0.5
    assert seq.meta["rectified"] and seq.calibration.is_rectified


def test_dataset_plan_lenses_reach_every_sequence(tmp_path):
    lens = (-0.3, 0.1, 0.0, 0.0)
    rig = RigSettings(width=48, height=36, focal_px=340.608 * 48 / 346, distortion_left=lens, distortion_right=lens)
    plan = DatasetPlan(n_train=0, n_val=0, n_test=0, duration_s=0.02, real_pair_in_test=True, rig=rig)
    (seq_dir,) = simulate_dataset(tmp_path, plan, workers=1, progress=False)
    seq = open_sequence(seq_dir)
    assert not seq.meta["rectified"] and not seq.calibration.is_rectified
    np.testing.assert_allclose(seq.calibration.dist_right, lens + (0.0,))


def test_dataset_plan_aps_frames_leave_the_events_unchanged(tmp_path):
    rig = RigSettings(width=48, height=36, focal_px=340.608 * 48 / 346)
    common = dict(n_train=1, n_val=0, n_test=0, duration_s=0.2, seed=3, real_pair_in_test=False, rig=rig)
    (plain,) = simulate_dataset(tmp_path / "plain", DatasetPlan(**common), workers=1, progress=False)
    (framed,) = simulate_dataset(tmp_path / "framed", DatasetPlan(**common, aps_rate_hz=15.0), workers=1,
                                 progress=False)
    a, b = open_sequence(plain), open_sequence(framed)
    assert a.frames("left") == [] and a.meta["settings"]["aps"]["rate_hz"] == 0.0
    assert b.events("left").equals(a.events("left")) and b.events("right").equals(a.events("right"))
    np.testing.assert_array_equal(a.label_times_us, b.label_times_us)
    frames = b.frames("left")
    assert [t for t, _ in frames] == [66_667, 133_333, 200_000]
    assert frames[0][1].dtype == np.uint8 and frames[0][1].shape == (36, 48) and len(b.frames("right")) == 3
    with pytest.raises(Exception, match="aps_rate_hz"):
        DatasetPlan(aps_rate_hz=-1.0)


def test_cli_simulate_dataset_aps_rate(tmp_path):
    rc = main(["simulate-dataset", "--out", str(tmp_path), "--train", "0", "--val", "1", "--test", "0",
               "--duration", "0.1", "--no-real-pair", "--aps-rate", "20", "--workers", "1"])
    assert rc == 0
    (seq_dir,) = list((tmp_path / "val").iterdir())
    assert [t for t, _ in open_sequence(seq_dir).frames("right")] == [50_000, 100_000]
