"""Training: paper loss, windows inside sequences, exact resume, CLI, budget; DDP (slow)."""

import csv
import json

import numpy as np
import pytest
import torch

from hybridstereo import UnsupportedPrecisionError, cpu_info, resolve_precision
from hybridstereo.io.dataset import SequenceWriter, open_sequence
from hybridstereo.learned import ModelSettingsError, load_weights
from hybridstereo.learned._data import CachedSplit, precompute_split
from hybridstereo.learned._weights import read_weights
from hybridstereo.learned._train import TrainSettings, paper_loss, parse_budget, train
from hybridstereo.synthetic import blinking_dot_pair

HEIGHT, WIDTH, PERIOD_US = 48, 96, 10_000


def _write_sequence(folder, seed, disparity_px, *, duration_us=60_000, label_us=PERIOD_US, meta=None):
    """A 200 Hz dot pattern at one disparity, labelled every ``label_us``."""
    disparity = np.full((HEIGHT, WIDTH), disparity_px, dtype=np.float32)
    left, right, gt = blinking_dot_pair(disparity, duration_us=duration_us, f_mod_hz=200.0, dot_density=0.3, rng=seed)
    with SequenceWriter(folder, width=WIDTH, height=HEIGHT) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        if meta:
            w.set_meta(meta)
        for t in range(label_us, duration_us + 1, label_us):
            w.add_disparity(t, gt)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    _write_sequence(root / "train" / "seq_a", 1, 4.0)
    _write_sequence(root / "train" / "seq_b", 2, 6.0)
    _write_sequence(root / "val" / "seq_c", 3, 5.0)
    return root


def tiny(**kwargs):
    base = dict(max_disp=16, batch_size=2, crop_schedule=((0, 32, 48), (3, 32, 64)), val_every=2,
                val_max_samples=2, epochs=2, seed=7)
    return TrainSettings(**{**base, **kwargs})


def test_paper_loss_known_answer():
    gt = torch.tensor([[[1.0, 2.0, float("nan"), 0.0, 20.0]]])
    exact = [gt.nan_to_num() for _ in range(4)]
    loss, stages = paper_loss(exact, gt, max_disp=16)
    assert float(loss) == 0.0 and stages == [0.0] * 4
    off = [gt.nan_to_num() + 2.0 for _ in range(4)]  # |e| = 2 -> SmoothL1 = 1.5 on the 2 valid pixels
    loss, stages = paper_loss(off, gt, max_disp=16)
    assert stages == [1.5] * 4 and abs(float(loss) - 1.5 * 2.7) < 1e-6


def test_precompute_windows_stay_inside_sequences(dataset, tmp_path):
    folder = precompute_split(dataset, "train", tmp_path, window_us=PERIOD_US, num_bins=3)
    split = CachedSplit(folder)
    times = sorted({s["t_us"] for s in split.samples})
    assert times[0] == 3 * PERIOD_US  # the first two labels would need bins before the first label window
    assert len(split) == 2 * 4 and {s["sequence"] for s in split.samples} == {"seq_a", "seq_b"}
    left, right, gt = split.sample(0, crop=(32, 48), offset=(8, 16))
    assert left.shape == right.shape == (3, 3, 32, 48) and gt.shape == (32, 48)
    from hybridstereo.representations import paper_image
    from hybridstereo.io.dataset import open_sequence

    seq = open_sequence(dataset / "train" / "seq_a")
    t = split.samples[0]["t_us"]
    expected = paper_image(seq.events("left"), times_us=[t - 2 * PERIOD_US, t - PERIOD_US, t], window_us=PERIOD_US)
    assert torch.allclose(split.sample(0)[0], torch.from_numpy(expected), atol=1e-6)
    assert np.array_equal(split.sample(0)[2].numpy(), seq.disparity(2), equal_nan=True)


def test_resume_is_bit_exact(dataset, tmp_path):
    settings = tiny()
    first = train(settings, dataset, tmp_path / "split", cache_dir=tmp_path / "cache", budget_steps=2, progress=False)
    assert first["step"] == 2
    with open(tmp_path / "split" / "metrics.csv", "a") as f:  # a row logged after the checkpoint, then a crash
        f.write("3,0,0.001,9.9,9.9,9.9,9.9,9.9,32,48,0.1,\n")
    second = train(settings, dataset, tmp_path / "split", cache_dir=tmp_path / "cache", budget_steps=2, progress=False)
    straight = train(settings, dataset, tmp_path / "straight", cache_dir=tmp_path / "cache", budget_steps=4,
                     progress=False)
    assert second["step"] == straight["step"] == 4
    a = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)
    for k in b["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    for sa, sb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        assert torch.equal(sa["exp_avg"], sb["exp_avg"])
    with open(tmp_path / "split" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4]
    assert [(int(r["crop_h"]), int(r["crop_w"])) for r in rows] == [(32, 48)] * 3 + [(32, 64)]  # curriculum
    assert rows[1]["val_epe"] and float(rows[1]["val_epe"]) >= 0
    best = load_weights(tmp_path / "split" / "best.safetensors")
    assert best.settings.max_disp == 16
    # "auto" was resolved once and stored beside the CPU that ran it
    assert settings.precision == "auto" and first["precision"] == second["precision"] == resolve_precision("auto")
    assert a["precision"] == first["precision"] and a["cpu"] == cpu_info().describe()
    meta = read_weights(tmp_path / "split" / "best.safetensors")[1]
    assert meta["precision"] == first["precision"] and meta["cpu"] == cpu_info().describe()
    with pytest.raises(ModelSettingsError, match="other settings"):
        train(tiny(seed=8), dataset, tmp_path / "split", cache_dir=tmp_path / "cache", budget_steps=1, progress=False)


def test_resume_keeps_the_precision_the_run_started_with(dataset, tmp_path, monkeypatch):
    settings = tiny(epochs=1)
    train(settings, dataset, tmp_path / "run", cache_dir=tmp_path / "cache", budget_steps=1, progress=False)
    path = tmp_path / "run" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    ckpt["precision"] = "bf16"  # as if started on a CPU with AMX-BF16
    torch.save(ckpt, path)
    monkeypatch.setenv("HYBRIDSTEREO_NO_BF16", "1")  # resumed where bf16 cannot run: it says so
    with pytest.raises(UnsupportedPrecisionError, match="started in bf16.*HYBRIDSTEREO_NO_BF16"):
        train(settings, dataset, tmp_path / "run", cache_dir=tmp_path / "cache", budget_steps=1, progress=False)
    monkeypatch.delenv("HYBRIDSTEREO_NO_BF16")
    ckpt["precision"] = "fp32"
    torch.save(ckpt, path)
    resumed = train(settings, dataset, tmp_path / "run", cache_dir=tmp_path / "cache", budget_steps=1,
                    progress=False)
    assert resumed["precision"] == "fp32" and resumed["step"] == 2


def test_plus_trains_and_cli(dataset, tmp_path, capsys, caplog):
    import logging

    from hybridstereo.cli import main

    caplog.set_level(logging.INFO, logger="hybridstereo.train")
    out = tmp_path / "plus"
    rc = main(["train", "--data", str(dataset), "--out", str(out), "--model", "activeeventnet_plus",
               "--num-bins", "2", "--max-disp", "16", "--batch-size", "2", "--crop-schedule", "0:32x48",
               "--val-every", "1", "--val-samples", "1", "--budget", "1steps", "--window-us", str(PERIOD_US),
               "--bn-batches", "3", "--no-augment"])
    assert rc == 0
    saved = json.loads((out / "settings.json").read_text())
    assert saved["model"] == "activeeventnet_plus" and saved["bn_batches"] == 3 and saved["augment"] is False
    assert (out / "best.safetensors").is_file()
    assert f"best weights: {out / 'best.safetensors'}" in capsys.readouterr().out  # train ends by naming them
    messages = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("step 1/") and "validation EPE" in m for m in messages), messages  # off a terminal
    assert any(m.startswith("caching ") for m in messages), messages


def test_settings_and_budget_validation():
    assert parse_budget("30m") == (None, 30.0) and parse_budget("12") == (12, None)
    assert parse_budget("5steps") == (5, None) and parse_budget("2h") == (None, 120.0)
    with pytest.raises(ModelSettingsError):
        parse_budget("soon")
    with pytest.raises(ModelSettingsError):
        tiny(crop_schedule=((0, 30, 64),))
    with pytest.raises(ModelSettingsError):
        tiny(model="psmnet")
    with pytest.raises(ModelSettingsError):
        tiny(max_disp=18)
    assert TrainSettings.from_json(tiny().to_json()) == tiny()


@pytest.mark.slow
def test_ddp_two_processes_gloo_via_torchrun(dataset, tmp_path):
    """``pytest tests/learned -m slow``: ``torchrun --nproc-per-node 2`` (gloo) trains two steps, rank 0 checkpoints."""
    import os
    import subprocess
    import sys

    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "hybridstereo", "train", "--data", str(dataset), "--out", str(out), "--max-disp", "16",
           "--batch-size", "2", "--crop-schedule", "0:32x48", "--val-every", "2", "--val-samples", "1",
           "--budget", "2steps", "--threads", "1", "--device", "cpu", "--window-us", str(PERIOD_US)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    ckpt = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 2
    with open(out / "metrics.csv") as f:
        assert len(list(csv.DictReader(f))) == 2


def test_other_representations_are_cached_as_float16(dataset, tmp_path):
    from hybridstereo.io.dataset import open_sequence
    from hybridstereo.representations import count_image

    split = CachedSplit(precompute_split(dataset, "val", tmp_path, window_us=PERIOD_US, representation="count_image"))
    assert split.left.dtype == np.float16 and split.channels == split.left.shape[2]
    seq = open_sequence(dataset / "val" / "seq_c")
    expected = count_image(seq.events("left"), times_us=[split.samples[0]["t_us"]], window_us=PERIOD_US)
    assert torch.allclose(split.sample(0)[0], torch.from_numpy(expected.astype(np.float16).astype(np.float32)))
    with pytest.raises(ModelSettingsError, match="representation"):
        precompute_split(dataset, "val", tmp_path / "x", window_us=PERIOD_US, representation="_private")


# ---------------------------------------------------------------- events + frames (issue 8)
FRAME_TIMES_US = (30_000, 40_000, 50_000, 60_000)  # recorded at 100 Hz from 30 ms on


def _write_framed_sequence(folder, seed, disparity_px):
    _write_sequence(folder, seed, disparity_px)
    rng = np.random.default_rng(seed)
    d = int(disparity_px)
    with SequenceWriter(folder, width=WIDTH, height=HEIGHT, overwrite=True) as w:  # same events, plus frames
        src = open_sequence(folder)
        left, right = src.events("left"), src.events("right")
        w.append_events("left", left)
        w.append_events("right", right)
        for i, t in enumerate(src.label_times_us):
            w.add_disparity(int(t), src.disparity(i))
        for t in FRAME_TIMES_US:
            texture = rng.integers(0, 256, (HEIGHT, WIDTH + d), dtype=np.uint8)
            w.add_frame("left", t, texture[:, d:])  # left x sees right x - d
            w.add_frame("right", t, texture[:, :WIDTH])


@pytest.fixture(scope="module")
def framed_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("framed")
    _write_framed_sequence(root / "train" / "seq_a", 1, 4.0)
    _write_framed_sequence(root / "train" / "seq_b", 2, 6.0)
    _write_framed_sequence(root / "val" / "seq_c", 3, 5.0)
    return root


def test_precompute_stores_the_newest_frame_at_the_frame_rate(framed_dataset, dataset, tmp_path):
    from hybridstereo.learned import frames_to_tensor
    from hybridstereo.learned._frames import MissingFramesError

    split = CachedSplit(precompute_split(framed_dataset, "train", tmp_path, window_us=PERIOD_US, num_bins=2,
                                         frame_rate_hz=50.0))
    assert split.has_frames and split.settings["frame_rate_hz"] == 50.0
    assert split.frames_left.dtype == np.uint8 and split.frames_left.shape == (len(split), HEIGHT, WIDTH)
    # 50 Hz keeps the last frame of each 20 ms period: 40 and 60 ms; labels at 20..60 ms
    seq_a = [k for k, s in enumerate(split.samples) if s["sequence"] == "seq_a"]
    assert [split.samples[k]["t_us"] for k in seq_a] == [20_000, 30_000, 40_000, 50_000, 60_000]
    np.testing.assert_array_equal(split.frame_age_us[seq_a], [np.inf, np.inf, 0, 10_000, 0])
    recorded = dict(open_sequence(framed_dataset / "train" / "seq_a").frames("right"))
    np.testing.assert_array_equal(split.frames_right[seq_a[3]], recorded[40_000])
    assert not split.frames_left[seq_a[0]].any()  # no frame yet: zeros (and age inf)
    parts = split.sample(seq_a[3], crop=(32, 48), offset=(8, 16))
    assert len(parts) == 6 and parts[3].shape == parts[4].shape == (1, 32, 48) and float(parts[5]) == 10_000
    torch.testing.assert_close(parts[4], frames_to_tensor(recorded[40_000][8:40, 16:64])[0])
    assert len(CachedSplit(precompute_split(framed_dataset, "train", tmp_path / "ev", window_us=PERIOD_US))
               .sample(0)) == 3  # no frames asked for: the events-only return
    with pytest.raises(MissingFramesError, match="--aps-rate"):
        precompute_split(dataset, "val", tmp_path / "none", window_us=PERIOD_US, frame_rate_hz=50.0)
    with pytest.raises(ModelSettingsError, match="above the recorded"):
        precompute_split(framed_dataset, "val", tmp_path / "fast", window_us=PERIOD_US, frame_rate_hz=200.0)


def fused(**kwargs):
    return tiny(**{"model": "activeeventnet_plus_fusion", "num_bins": 2, "window_us": PERIOD_US,
                   "frame_rate_hz": 50.0, **kwargs})


@pytest.mark.parametrize("modality", ["events", "frames", "events+frames"])
def test_fusion_trains_for_each_modality(framed_dataset, tmp_path, modality):
    settings = fused(modality=modality, frame_rate_hz=0.0 if modality == "events" else 50.0)
    summary = train(settings, framed_dataset, tmp_path / "run", budget_steps=2, progress=False)
    assert summary["step"] == 2 and np.isfinite(summary["last_loss"]) and np.isfinite(summary["best_val_epe"])
    best = load_weights(tmp_path / "run" / "best.safetensors")
    assert type(best).__name__ == "ActiveEventNetPlusFusion" and best.settings.modality == modality
    assert summary["cache_dir"].endswith("-F50" if modality != "events" else "-T2")


def test_fusion_resume_is_bit_exact_and_frames_matter(framed_dataset, tmp_path):
    settings = fused(modality="events+frames")
    cache = tmp_path / "cache"
    train(settings, framed_dataset, tmp_path / "split", cache_dir=cache, budget_steps=2, progress=False)
    train(settings, framed_dataset, tmp_path / "split", cache_dir=cache, budget_steps=2, progress=False)
    train(settings, framed_dataset, tmp_path / "straight", cache_dir=cache, budget_steps=4, progress=False)
    a = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)
    assert a["step"] == b["step"] == 4
    for k in b["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert any(k.startswith("frame_") and not torch.equal(b["model"][k], v)  # the frame branch was trained
               for k, v in fused(modality="events+frames").build_model().state_dict().items()
               if v.is_floating_point())


def test_fusion_trains_with_curriculum_scenes_on_its_events_path(framed_dataset, tmp_path):
    """Random-dot scenes have no APS frame: in a frames batch they come with zero frames and an infinite age
    (the cache's "no frame yet"), so the fusion trains its event path on them; a frames-only run refuses them."""
    from hybridstereo.learned import frames_to_tensor
    from hybridstereo.learned._curriculum import CurriculumSettings
    from hybridstereo.learned._samples import StepBatches

    split = CachedSplit(precompute_split(framed_dataset, "train", tmp_path / "cache", window_us=PERIOD_US,
                                         num_bins=2, frame_rate_hz=50.0))
    batches = StepBatches(split, batch_size=4, num_bins=2, seed=0, crop_at=lambda step: (32, 48), curriculum=0.5,
                          augment=False, curriculum_settings=CurriculumSettings(max_disp=16), total_steps=3)
    left, right, gt, _, _, frames = batches[1]
    assert left.shape[0] == 4 and frames["frames_left"].shape == frames["frames_right"].shape == (4, 1, 32, 48)
    ages = frames["frame_age_us"]
    assert torch.isinf(ages[2:]).all()  # the two curriculum scenes: no frame
    blank = frames_to_tensor(np.zeros((32, 48), np.uint8))[0]
    for k in (2, 3):
        assert torch.equal(frames["frames_left"][k], blank) and torch.equal(frames["frames_right"][k], blank)
    summary = train(fused(modality="events+frames", curriculum=0.5), framed_dataset, tmp_path / "run",
                    budget_steps=2, progress=False)
    assert summary["step"] == 2 and np.isfinite(summary["last_loss"])
    with pytest.raises(ModelSettingsError, match="frames-only"):
        fused(modality="frames", curriculum=0.5)


def test_fusion_settings_validation():
    with pytest.raises(ModelSettingsError, match="frame_rate_hz"):
        fused(modality="frames", frame_rate_hz=0.0)
    with pytest.raises(ModelSettingsError, match="frame_rate_hz"):
        fused(modality="events")  # frames at 50 Hz that the modality would never use
    with pytest.raises(ModelSettingsError, match="activeeventnet_plus_fusion"):
        tiny(model="activeeventnet_plus", modality="events+frames", frame_rate_hz=15.0)
    with pytest.raises(ModelSettingsError, match="modality"):
        fused(modality="rgb")
    assert TrainSettings.from_json(fused(modality="frames").to_json()) == fused(modality="frames")
    assert TrainSettings().modality == "events" and TrainSettings().frame_rate_hz == 0.0


def test_cli_trains_the_fusion_with_modality_and_frame_rate(framed_dataset, tmp_path):
    from hybridstereo.cli import main

    out = tmp_path / "cli"
    rc = main(["train", "--data", str(framed_dataset), "--out", str(out), "--model", "activeeventnet_plus_fusion",
               "--modality", "frames", "--frame-rate", "50", "--num-bins", "2", "--max-disp", "16",
               "--batch-size", "2", "--crop-schedule", "0:32x48", "--val-every", "1", "--val-samples", "1",
               "--budget", "1steps", "--window-us", str(PERIOD_US)])
    assert rc == 0
    saved = json.loads((out / "settings.json").read_text())
    assert saved["modality"] == "frames" and saved["frame_rate_hz"] == 50.0


def test_precompute_refuses_a_split_of_mixed_sensor_sizes(dataset, tmp_path):
    root = tmp_path / "mixed"
    _write_sequence(root / "test" / "a_rig", 1, 4.0)
    other = np.full((HEIGHT, WIDTH - 16), 3.0, dtype=np.float32)
    left, right, gt = blinking_dot_pair(other, duration_us=60_000, f_mod_hz=200.0, dot_density=0.3, rng=2)
    with SequenceWriter(root / "test" / "b_other", width=WIDTH - 16, height=HEIGHT) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        for t in range(PERIOD_US, 60_001, PERIOD_US):
            w.add_disparity(t, gt)
    with pytest.raises(ModelSettingsError, match=r"b_other: sensor 80x48 differs from 96x48 of a_rig"):
        precompute_split(root, "test", tmp_path / "cache", window_us=PERIOD_US)


def test_time_surface_cache_decays_over_a_third_of_the_bin(dataset, tmp_path):
    from hybridstereo.io.dataset import open_sequence
    from hybridstereo.representations import time_surface

    split = CachedSplit(precompute_split(dataset, "val", tmp_path, window_us=PERIOD_US, representation="time_surface"))
    seq = open_sequence(dataset / "val" / "seq_c")
    t = split.samples[0]["t_us"]
    expected = time_surface(seq.events("left"), tau_us=PERIOD_US / 3, times_us=[t], window_us=PERIOD_US)
    assert torch.allclose(split.sample(0)[0], torch.from_numpy(expected.astype(np.float16).astype(np.float32)))


def test_plus_starts_from_activeeventnet_weights(dataset, tmp_path):
    from hybridstereo.learned import ActiveEventNet, ActiveEventNetPlus, WeightsError, save_weights
    from hybridstereo.learned._weights import transfer_weights

    torch.manual_seed(0)
    single = ActiveEventNet(max_disp=16)
    save_weights(single, tmp_path / "aen.safetensors")
    plus = ActiveEventNetPlus(max_disp=16, num_bins=2)
    left_out = transfer_weights(tmp_path / "aen.safetensors", plus)
    assert left_out and all(k.startswith("temporal.") for k in left_out)
    for k, v in single.state_dict().items():
        assert torch.equal(plus.state_dict()[k], v), k
    with pytest.raises(WeightsError, match="no tensor"):
        transfer_weights(tmp_path / "aen.safetensors", torch.nn.Linear(2, 2))
    train(tiny(model="activeeventnet_plus", num_bins=2, epochs=1), dataset, tmp_path / "run",
          cache_dir=tmp_path / "cache", budget_steps=1, progress=False, init_weights=tmp_path / "aen.safetensors")
    note = (tmp_path / "run" / "init_weights.txt").read_text()
    assert "aen.safetensors" in note and "temporal." in note


def test_curriculum_run_resumes_only_with_the_same_scene_generator(dataset, tmp_path):
    settings = tiny(curriculum=0.5, epochs=1)
    first = train(settings, dataset, tmp_path / "run", cache_dir=tmp_path / "cache", budget_steps=1, progress=False)
    assert first["step"] == 1
    path = tmp_path / "run" / "checkpoint.pt"
    ckpt = torch.load(path, weights_only=True)
    ckpt["curriculum_version"] = 1
    torch.save(ckpt, path)
    with pytest.raises(ModelSettingsError, match="generator version 1"):
        train(settings, dataset, tmp_path / "run", cache_dir=tmp_path / "cache", budget_steps=1, progress=False)


def test_seeded_network_trains_on_simulated_seeds_and_resumes_exactly(dataset, tmp_path):
    from hybridstereo.learned import ActiveEventNetPlusSeeded

    settings = tiny(model="activeeventnet_plus_seeded", num_bins=2, curriculum=0.5, window_us=PERIOD_US)
    kwargs = dict(cache_dir=tmp_path / "cache", progress=False)
    train(settings, dataset, tmp_path / "split", budget_steps=2, **kwargs)
    second = train(settings, dataset, tmp_path / "split", budget_steps=2, **kwargs)
    train(settings, dataset, tmp_path / "straight", budget_steps=4, **kwargs)
    assert second["step"] == 4
    a = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)["model"]
    for k in b:
        assert torch.equal(a[k], b[k]), k
    with open(tmp_path / "split" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert all(float(r["loss"]) > 0 for r in rows) and rows[1]["val_epe"]
    best = load_weights(tmp_path / "split" / "best.safetensors")
    assert isinstance(best, ActiveEventNetPlusSeeded) and best.settings.num_bins == 2
    with pytest.raises(ModelSettingsError, match="paper images"):
        tiny(model="activeeventnet_plus_seeded", representation="voxel_grid")


def test_seeded_network_trains_on_census_pattern_answers_precomputed_per_sample(tmp_path):
    from hybridstereo.learned import frames_to_tensor
    from hybridstereo.learned._curriculum import CurriculumSettings
    from hybridstereo.learned._samples import StepBatches
    from hybridstereo.learned._seed_cache import CachedSeeds, precompute_seeds, seed_folder

    dataset = tmp_path / "data"
    for split, name, seed, disparity_px in (("train", "seq_a", 1, 4.0), ("train", "seq_b", 2, 6.0),
                                            ("val", "seq_c", 3, 5.0)):  # 0.1 s, the projector frequency known
        _write_sequence(dataset / split / name, seed, disparity_px, duration_us=100_000, label_us=2 * PERIOD_US,
                        meta={"projector_frequency_hz": 200.0})

    settings = tiny(model="activeeventnet_plus_seeded", num_bins=2, curriculum=0.0, window_us=2 * PERIOD_US,
                    seed_method="census_pattern")
    summary = train(settings, dataset, tmp_path / "run", budget_steps=2, cache_dir=tmp_path / "cache", progress=False)
    assert summary["step"] == 2 and np.isfinite(summary["best_val_epe"])
    assert TrainSettings.from_json(settings.to_json()) == settings
    split = CachedSplit(tmp_path / "cache" / "train")
    folder = seed_folder(tmp_path / "cache" / "train", "census_pattern", 16)
    seeds = CachedSeeds(folder)
    assert len(seeds) == len(split)
    # the stored answers are census_pattern's on these scenes of one known disparity: dense and sub-pixel
    for i, s in enumerate(split.samples):
        seed, confidence = seeds.crop(i)
        truth = {"seq_a": 4.0, "seq_b": 6.0}[s["sequence"]]
        answered = np.isfinite(seed)
        assert answered.mean() > 0.3, s
        assert np.median(np.abs(seed[answered] - truth)) < 0.5, s
        assert np.array_equal(np.isfinite(confidence), answered) and (confidence[answered] >= 0).all()
    # precomputed once: a second call finds the folder complete and leaves it as it is
    stamp = (folder / "seed.npy").stat().st_mtime_ns
    precompute_seeds(dataset, "train", tmp_path / "cache" / "train", method="census_pattern", max_disp=16)
    assert (folder / "seed.npy").stat().st_mtime_ns == stamp
    # each batch sample carries the stored answer of its sample (full-frame crops: no offset to guess)
    batches = StepBatches(split, batch_size=2, num_bins=2, seed=0, crop_at=lambda step: (HEIGHT, WIDTH),
                          curriculum=0.0, augment=True, curriculum_settings=CurriculumSettings(max_disp=16),
                          total_steps=3, seeds=True, real_seeds=seeds)
    stored = [seeds.crop(i)[0] for i in range(len(seeds))]
    for step in range(3):
        batch_seeds = batches[step][-1]["seed"].numpy()
        for s in batch_seeds:
            assert any(np.array_equal(s, x, equal_nan=True) for x in stored)
    with pytest.raises(ModelSettingsError, match="seed_method"):
        tiny(seed_method="census_pattern")  # a network without a seed input
    with pytest.raises(ModelSettingsError, match="seed_method must be one of"):
        tiny(model="activeeventnet_plus_seeded", seed_method="oracle")


def test_seeded_band_width_reaches_the_network_and_its_weights(tmp_path):
    """``band_px`` (the band-width ablation) builds a band of 2·band_px + 1 disparities and travels with the weights."""
    from hybridstereo.learned import save_weights

    net = tiny(model="activeeventnet_plus_seeded", band_px=2).build_model()
    torch.testing.assert_close(net.offsets, torch.arange(-2.0, 3.0))
    save_weights(net, tmp_path / "w.safetensors")
    assert load_weights(tmp_path / "w.safetensors").settings.band_px == 2
    old = json.loads(tiny(model="activeeventnet_plus_seeded").to_json())
    del old["band_px"]  # a checkpoint written before the setting existed resumes with the default band
    assert TrainSettings.from_json(json.dumps(old)).band_px == 4
    with pytest.raises(ModelSettingsError, match="band_px is for"):
        tiny(band_px=2)  # a network without a band


def test_distillation_loss_known_answer():
    from hybridstereo.learned._loss import distillation_loss

    gt = torch.tensor([[[1.0, 2.0, float("nan"), 0.0, 20.0, 3.0]]])
    teacher = torch.tensor([[[1.5, 2.0, 9.0, 9.0, 9.0, float("nan")]]])
    student = torch.tensor([[[1.5, 4.0, 0.0, 0.0, 0.0, 0.0]]])
    # only pixels 0 and 1 count (valid gt below max_disp, finite teacher): |e| = 0 and 2 -> (0 + 1.5) / 2
    assert float(distillation_loss(student, teacher, gt, max_disp=16)) == pytest.approx(0.75)
    assert float(distillation_loss(teacher.nan_to_num(), teacher, gt, max_disp=16)) == 0.0


def test_seeded_network_distils_from_a_teacher_file_and_resumes_only_with_it(dataset, tmp_path):
    from hybridstereo.learned import save_weights

    teacher_settings = tiny(model="activeeventnet_plus_seeded", num_bins=2, refine_width=8)
    teacher = teacher_settings.build_model()
    torch.nn.init.normal_(teacher.refine.residual.weight, std=0.5)  # a teacher whose answer is not the filled seed
    save_weights(teacher, tmp_path / "teacher.safetensors")
    kwargs = dict(cache_dir=tmp_path / "cache", progress=False)
    common = dict(model="activeeventnet_plus_seeded", num_bins=2, refine_width=4, curriculum=0.5, window_us=PERIOD_US)
    taught = tiny(**common, teacher=str(tmp_path / "teacher.safetensors"), distill_weight=10.0)
    assert TrainSettings.from_json(taught.to_json()) == taught
    train(taught, dataset, tmp_path / "taught", budget_steps=2, **kwargs)
    train(tiny(**common), dataset, tmp_path / "plain", budget_steps=2, **kwargs)
    rows = {}
    for name in ("taught", "plain"):
        with open(tmp_path / name / "metrics.csv") as f:
            rows[name] = list(csv.DictReader(f))
    # the same batches and start: the first step's loss differs by the distillation term alone (> 0)
    assert float(rows["taught"][0]["loss"]) > float(rows["plain"][0]["loss"])
    assert rows["taught"][0]["loss0"] == rows["plain"][0]["loss0"]
    ckpt = torch.load(tmp_path / "taught" / "checkpoint.pt", weights_only=True)
    assert len(ckpt["teacher_sha256"]) == 64
    assert train(taught, dataset, tmp_path / "taught", budget_steps=1, **kwargs)["step"] == 3
    torch.nn.init.normal_(teacher.refine.residual.weight, std=0.5)
    save_weights(teacher, tmp_path / "teacher.safetensors")  # the file changed under the run
    with pytest.raises(ModelSettingsError, match="another teacher file"):
        train(taught, dataset, tmp_path / "taught", budget_steps=1, **kwargs)
    with pytest.raises(ModelSettingsError, match="teacher: .* has num_bins=2"):
        train(tiny(**{**common, "num_bins": 3}, teacher=str(tmp_path / "teacher.safetensors")), dataset,
              tmp_path / "bins", budget_steps=1, **kwargs)
    with pytest.raises(ModelSettingsError, match="teacher .* is for model='activeeventnet_plus_seeded'"):
        tiny(teacher=str(tmp_path / "teacher.safetensors"))


def test_train_only_updates_the_named_parts_and_freezes_the_rest(dataset, tmp_path):
    settings = tiny(model="activeeventnet_plus_seeded", num_bins=2, refine_width=4, curriculum=0.5,
                    window_us=PERIOD_US, train_only=("refine",), ema_decay=0.0)
    assert TrainSettings.from_json(settings.to_json()) == settings
    start = settings.build_model().state_dict()
    train(settings, dataset, tmp_path / "run", budget_steps=2, cache_dir=tmp_path / "cache", progress=False)
    after = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)["model"]
    weights = [k for k in start if k.endswith("weight") and start[k].ndim > 1]
    frozen = [k for k in weights if not k.startswith("refine.")]
    assert frozen and all(torch.equal(after[k], start[k]) for k in frozen)
    assert any(not torch.equal(after[k], start[k]) for k in weights if k.startswith("refine."))
    with pytest.raises(ModelSettingsError, match="train_only: \\['decoder'\\] are not parts"):
        tiny(model="activeeventnet_plus_seeded", train_only=("decoder",))
