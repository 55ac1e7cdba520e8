"""The paper's modality table on simulated data: events vs frames vs events + frames at 5, 10, 15 Hz.

For every frame rate (``--rates``, default 5 10 15 Hz) and modality (``events``, ``frames``,
``events+frames``) this trains ``activeeventnet_plus_fusion`` with the same training function as
``hybridstereo train`` (:func:`hybridstereo.learned._train.train`, ``--budget`` each, e.g. ``30m`` or
``500steps``) and scores it with the same method as ``hybridstereo eval --methods
activeeventnet_plus_fusion`` on three simulated test scenes — normal light, low light and high speed
— printing one table: EPE, RMSE, D1-all (frame-averaged over all scenes' labels), density, the median
runtime per label (this machine, torch thread count printed), and EPE / D1 per scene. The events
row does not depend on the frame rate, so it is trained and scored once; it is the peer the other
rows compare against (the ``EPE ÷ events`` column).

Data (everything cached under ``--data``, so a rerun trains and scores only what is missing):

* ``DATA/train`` (``--train`` sequences), ``DATA/val`` (``--val``): the default simulated plan
  (:class:`hybridstereo.sim.DatasetPlan`) with APS frames at 30 Hz, the rate 5, 10 and 15 Hz are
  subsampled from exactly (the frame kept is the last of each period);
* ``DATA/scenes/<scene>``: the three test scenes (indoor normal light, indoor low light,
  high-speed preset), projector on, frames at 30 Hz;
* ``DATA/runs/<modality>-<rate>Hz``: training runs (resumed when the budget is raised; the budget
  counts per invocation), evaluated with their last weights (``last.safetensors``, written from the
  checkpoint so that a short budget without a validation step still gives weights).

Run from the repository root (long: one training per row; run it under ``nice``)::

    nice -n 19 .venv/bin/python benchmarks/modality.py --budget 30m
    # a quick end-to-end check on a small rig (a few minutes on 2 cores):
    nice -n 19 .venv/bin/python benchmarks/modality.py --data /tmp/modality --width 96 --max-disp 32 \\
        --train 1 --val 1 --duration 0.3 --budget 2steps --crop 32x64 --max-labels 2 --rates 5 15
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from hybridstereo import cpu_info

MODALITIES = ("events", "frames", "events+frames")
SCENES = (("normal light", dict(preset="indoor", light="normal")),
          ("low light", dict(preset="indoor", light="low")),
          ("high speed", dict(preset="high-speed")))
RECORDED_RATE_HZ = 30.0  # 5, 10 and 15 Hz divide it


def rig(width: int | None):
    from hybridstereo.sim import RigSettings

    if width is None:
        return RigSettings()
    return RigSettings(width=width, height=int(round(260 * width / 346)), focal_px=340.608 * width / 346)


def training_data(data: Path, args) -> None:
    from hybridstereo.sim import DatasetPlan, simulate_dataset

    plan = DatasetPlan(n_train=args.train, n_val=args.val, n_test=0, duration_s=args.duration, seed=args.seed,
                       real_pair_in_test=False, rig=rig(args.width), aps_rate_hz=RECORDED_RATE_HZ)
    written = simulate_dataset(data, plan, progress=True)
    if written:
        print(f"simulated {len(written)} training/validation sequence(s) in {data}", flush=True)


def test_scenes(data: Path, args) -> dict:
    """Scene name → opened recording (simulated first when missing)."""
    from hybridstereo.io.dataset import open_sequence
    from hybridstereo.sim import APSSettings, SimulationSettings, write_sequence

    out = {}
    for name, kwargs in SCENES:
        kwargs = dict(kwargs)
        preset = kwargs.pop("preset")
        duration = min(args.duration, 0.5) if preset == "high-speed" else args.duration  # fast scenes are slow to simulate
        settings = SimulationSettings.from_preset(preset, duration_s=duration, seed=args.seed + 101, rig=rig(args.width),
                                                  aps=APSSettings(rate_hz=RECORDED_RATE_HZ), **kwargs)
        seq_dir = data / "scenes" / name.replace(" ", "-")
        if not (seq_dir / "meta.json").is_file():
            print(f"simulating test scene {name} ({duration:g} s) ...", flush=True)
            write_sequence(settings, seq_dir)
        out[name] = open_sequence(seq_dir)
    return out


def train_row(data: Path, modality: str, rate: float, args) -> Path:
    """Train one row (resumable) and return its last weights."""
    import torch

    from hybridstereo.learned import save_weights
    from hybridstereo.learned._train import TrainSettings, parse_budget, train

    h, w = (int(v) for v in args.crop.lower().split("x"))
    settings = TrainSettings(model="activeeventnet_plus_fusion", modality=modality,
                             frame_rate_hz=0.0 if modality == "events" else float(rate), max_disp=args.max_disp,
                             num_bins=args.num_bins, batch_size=args.batch_size, crop_schedule=((0, h, w),),
                             seed=args.seed, val_every=args.val_every, val_max_samples=4)
    run = data / "runs" / (modality.replace("+", "_") + ("" if modality == "events" else f"-{rate:g}Hz"))
    steps, minutes = parse_budget(args.budget)
    t0 = time.monotonic()
    summary = train(settings, data, run, budget_steps=steps, budget_minutes=minutes, progress=False)
    print(f"trained {run.name}: step {summary['step']}, last loss {summary['last_loss']:.3f} "
          f"({time.monotonic() - t0:.0f} s)", flush=True)
    ckpt = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=True)
    model = settings.build_model()
    model.load_state_dict(ckpt["model"])
    return save_weights(model, run / "last.safetensors",
                        metadata={"step": ckpt["step"], "train_settings": settings.to_json()})


def score_row(weights: Path, modality: str, rate: float, scenes: dict, args) -> dict:
    """Frame-level metrics of one trained row on every scene: {scene: [frame dicts]}."""
    from hybridstereo.evaluation import EvalSettings, evaluate_sequence, make_method

    method = make_method("activeeventnet_plus_fusion", weights=weights, modality=modality,
                         frame_rate_hz=None if modality == "events" else float(rate))
    settings = EvalSettings(max_labels=args.max_labels)
    return {name: evaluate_sequence(rec, method, settings)["frames"] for name, rec in scenes.items()}


def fmt(v: float, digits: int = 3) -> str:
    return "nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("out/modality"), help="datasets and runs (cached)")
    ap.add_argument("--budget", default="30m", help="training budget per row: '30m', '2h', '500steps'")
    ap.add_argument("--rates", type=float, nargs="+", default=[5.0, 10.0, 15.0], help="frame rates (Hz)")
    ap.add_argument("--modalities", nargs="+", choices=MODALITIES, default=list(MODALITIES))
    ap.add_argument("--train", type=int, default=6, help="training sequences")
    ap.add_argument("--val", type=int, default=1, help="validation sequences")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per sequence (high speed ≤ 0.5)")
    ap.add_argument("--width", type=int, default=None, help="rig width in px (default the DAVIS346's 346)")
    ap.add_argument("--max-disp", type=int, default=192)
    ap.add_argument("--num-bins", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--crop", default="128x256", help="training crop HxW (multiples of 16)")
    ap.add_argument("--val-every", type=int, default=500)
    ap.add_argument("--max-labels", type=int, default=16, help="labels scored per scene")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only

    import torch

    from hybridstereo.evaluation import average_frames

    if args.threads:
        torch.set_num_threads(args.threads)
    if max(args.rates) > RECORDED_RATE_HZ:
        ap.error(f"--rates: at most the recorded {RECORDED_RATE_HZ:g} Hz")
    data = args.data
    training_data(data, args)
    scenes = test_scenes(data, args)
    rows = []
    for modality in args.modalities:
        for rate in ([math.nan] if modality == "events" else args.rates):
            weights = train_row(data, modality, rate, args)
            rows.append((modality, rate, score_row(weights, modality, rate, scenes, args)))

    overall = {(m, r): average_frames([f for fr in per.values() for f in fr]) for m, r, per in rows}
    runtime = {(m, r): float(np.median([f["ms"] for fr in per.values() for f in fr])) for m, r, per in rows}
    events_epe = next((overall[(m, r)]["epe"] for m, r, _ in rows if m == "events"), math.nan)
    names = [name for name, _ in SCENES]
    header = ["modality", "frames Hz", "EPE", "RMSE", "D1-all", "density", "ms", "EPE ÷ events",
              *(f"EPE / D1 {n}" for n in names)]
    print(f"\n### Modality table (simulated; budget {args.budget} per row; {torch.get_num_threads()} torch "
          f"threads, CPU; errors frame-averaged over {len(scenes)} scenes × ≤ {args.max_labels} labels)\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for m, r, per in rows:
        s = overall[(m, r)]
        scene_cells = []
        for n in names:
            a = average_frames(per[n])
            scene_cells.append(f"{fmt(a['epe'])} / {fmt(a['d1'])}")
        ratio = s["epe"] / events_epe if events_epe and not math.isnan(events_epe) else math.nan
        print("| " + " | ".join([m, "–" if math.isnan(r) else f"{r:g}", fmt(s["epe"]), fmt(s["rmse"]), fmt(s["d1"]),
                                 fmt(s["density"]), fmt(runtime[(m, r)], 1), fmt(ratio, 2), *scene_cells]) + " |")
    print("\nms: median wall time per label of the evaluation method (event images + network; frames read once "
          "per scene).")


if __name__ == "__main__":
    main()
