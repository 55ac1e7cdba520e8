"""The paper's modality table on simulated data: events vs frames vs events + frames at 5, 10, 15 Hz.

For every frame rate (``--rates``, default 5 10 15 Hz) and modality (``events``, ``frames``,
``events+frames``) this trains ``activeeventnet_plus_fusion`` with the same training function as
``hybridstereo train`` (:func:`hybridstereo.learned.training.train`, ``--budget`` each, e.g. ``30m`` or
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
  counts per invocation), evaluated with their validated weights (``best.safetensors``: the weight
  average with re-estimated BatchNorm statistics, chosen on ``--val-samples`` fixed validation
  samples) or, when no validation ran yet, their last weights (``last.safetensors``, written from the
  checkpoint).

Equal training per row: give the budget in steps (``--budget 200steps``). Every row then sees the same
number of training *samples* (steps × ``--batch-size``) whatever its cost per step; the cosine
schedule spans exactly the budget and the run validates at its last step. A wall-time budget
(``30m``) gives the cheap frame-only rows several times the samples of the event rows.

Fine-tuning (``--init-weights FILE``, e.g. the shipped ActiveEventNet+): every row starts from that
file's tensors wherever name and shape match (the event path of the fusion; the hourglasses and heads
of the frame-only row), with the file's architecture (max_disp, cost volume, temporal cell, bins);
the frame branch and the fusion attention start fresh.

Run from the repository root (long: one training per row; run it under ``nice``)::

    nice -n 19 .venv/bin/python benchmarks/modality.py --budget 30m
    # the table of the README: every row fine-tuned from the shipped ActiveEventNet+ for 200 steps
    nice -n 19 .venv/bin/python benchmarks/modality.py --data /work/data/modality --train 48 --val 12 \\
        --duration 1.0 --budget 200steps --crop 96x192 --rates 5 15 --val-samples 100 --threads 1 \\
        --init-weights hybridstereo/weights/activeeventnet_plus.safetensors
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
    written = simulate_dataset(data, plan, progress=True, workers=args.workers)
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


def architecture(args) -> dict:
    """Network settings of every row: the ``--init-weights`` file's (so all its tensors transfer) or the flags."""
    from dataclasses import asdict

    from hybridstereo.learned import load_weights

    if args.init_weights is None:
        return dict(max_disp=args.max_disp, num_bins=args.num_bins)
    net = asdict(load_weights(args.init_weights).settings)
    keys = ("max_disp", "num_bins", "cost_volume", "conv", "temporal_cell", "temporal_residual")
    return {k: net[k] for k in keys if k in net}


def train_row(data: Path, modality: str, rate: float, net: dict, args) -> tuple[Path, int]:
    """Train one row (resumable); returns its validated weights (before a validation, its last ones) and step."""
    import torch

    from safetensors import safe_open

    from hybridstereo.learned import save_weights
    from hybridstereo.learned.training import TrainSettings, parse_budget, train

    h, w = (int(v) for v in args.crop.lower().split("x"))
    steps, minutes = parse_budget(args.budget)
    schedule = {} if steps is None else dict(total_steps=steps, warmup_steps=min(args.warmup_steps, steps // 4))
    settings = TrainSettings(model="activeeventnet_plus_fusion", modality=modality,
                             frame_rate_hz=0.0 if modality == "events" else float(rate), **net,
                             batch_size=args.batch_size, crop_schedule=((0, h, w),), lr=args.lr, **schedule,
                             seed=args.seed, val_every=args.val_every or steps or 500, val_max_samples=args.val_samples)
    run = data / "runs" / (modality.replace("+", "_") + ("" if modality == "events" else f"-{rate:g}Hz"))
    t0 = time.monotonic()
    summary = train(settings, data, run, budget_steps=steps, budget_minutes=minutes, progress=False,
                    init_weights=args.init_weights)
    print(f"trained {run.name}: step {summary['step']}, last loss {summary['last_loss']:.3f}, best validation "
          f"{summary['best_val_epe']:.3f} ({time.monotonic() - t0:.0f} s)", flush=True)
    ckpt = torch.load(run / "checkpoint.pt", map_location="cpu", weights_only=True)
    best = run / "best.safetensors"
    if best.is_file():
        with safe_open(str(best), framework="pt") as f:
            if int((f.metadata() or {}).get("step", -1)) == int(ckpt["step"]):
                return best, int(ckpt["step"])
    model = settings.build_model()
    model.load_state_dict(ckpt["model"])
    return save_weights(model, run / "last.safetensors",
                        metadata={"step": ckpt["step"], "train_settings": settings.to_json()}), int(ckpt["step"])


def reference(scenes: dict, bins: int, args) -> dict:
    """census_pattern on every scene, as the fair protocol's reference: {scene: evaluate_sequence result}."""
    from hybridstereo.evaluation import EvalSettings, evaluate_sequence, make_method

    method = make_method("census_pattern")
    settings = EvalSettings(max_labels=args.max_labels)
    return {name: evaluate_sequence(rec, method, settings, history_bins=bins, is_reference=True)
            for name, rec in scenes.items()}


def floor(scenes: dict, ref: dict, bins: int, args) -> dict:
    """The floor on the reference's labels (every pixel the median of the frame's valid gt): {scene: [frames]}."""
    from hybridstereo.evaluation import EvalSettings, floor_frames

    settings = EvalSettings(max_labels=args.max_labels)
    return {name: floor_frames(rec, settings, history_bins=bins, reference_masks=ref[name]["masks"])
            for name, rec in scenes.items()}


def score(method, scenes: dict, ref: dict, bins: int, args) -> dict:
    """Frame-level metrics of one method on every scene, on the reference's labels: {scene: [frame dicts]}."""
    from hybridstereo.evaluation import EvalSettings, evaluate_sequence

    settings = EvalSettings(max_labels=args.max_labels)
    return {name: evaluate_sequence(rec, method, settings, history_bins=bins,
                                    reference_masks=ref[name]["masks"])["frames"]
            for name, rec in scenes.items()}


def row_method(weights: Path, modality: str, rate: float):
    from hybridstereo.evaluation import make_method

    return make_method("activeeventnet_plus_fusion", weights=weights, modality=modality,
                       frame_rate_hz=None if modality == "events" else float(rate))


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
    ap.add_argument("--val-every", type=int, default=None,
                    help="validation interval in steps (default: the step budget, i.e. once at the end; else 500)")
    ap.add_argument("--val-samples", type=int, default=4, help="fixed validation samples")
    ap.add_argument("--lr", type=float, default=1e-3, help="peak learning rate (AdamW, cosine)")
    ap.add_argument("--warmup-steps", type=int, default=25, help="linear warm-up (at most a quarter of the budget)")
    ap.add_argument("--init-weights", type=Path, default=None,
                    help="weights every row is fine-tuned from (e.g. the shipped ActiveEventNet+)")
    ap.add_argument("--workers", type=int, default=None, help="simulation processes (default: CPU count)")
    ap.add_argument("--simulate-only", action="store_true", help="write the data, train nothing")
    ap.add_argument("--train-only", action="store_true",
                    help="train the rows, score nothing (e.g. rows split over two processes, then one scoring run)")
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
    if args.simulate_only:
        return
    net = architecture(args)
    trained = [(modality, rate, *train_row(data, modality, rate, net, args))
               for modality in args.modalities for rate in ([math.nan] if modality == "events" else args.rates)]
    if args.train_only:
        return
    from hybridstereo.evaluation import make_method

    bins = int(net["num_bins"])
    ref = reference(scenes, bins, args)
    rows = [("floor", math.nan, "–", floor(scenes, ref, bins, args)),
            ("census_pattern (filled)", math.nan, "–", {n: r["frames"] for n, r in ref.items()})]
    if args.init_weights is not None:  # the starting point: what fine-tuning on this data changed
        start = make_method("activeeventnet_plus", weights=args.init_weights)
        rows.append(("events, not fine-tuned", math.nan, "0", score(start, scenes, ref, bins, args)))
    for modality, rate, weights, step in trained:
        rows.append((modality, rate, str(step), score(row_method(weights, modality, rate), scenes, ref, bins, args)))

    def view(frames, name):
        return average_frames([f["views"][name] for f in frames])

    names = [name for name, _ in SCENES]
    floor_epe = view([f for fr in rows[0][3].values() for f in fr], "dense")["epe"]
    header = ["modality", "frames Hz", "steps", "dense EPE", "dense D1-all", "density", "EPE on census_pattern px",
              "floor EPE / EPE", "ms", *(f"dense EPE / D1 {n}" for n in names)]
    start = "" if args.init_weights is None else f"fine-tuned from {args.init_weights}; "
    print(f"\n### Modality table (simulated; {start}budget {args.budget} per row, batch {args.batch_size}; "
          f"{torch.get_num_threads()} torch threads, CPU; frame-averaged over {len(scenes)} scenes × ≤ "
          f"{args.max_labels} labels, the same labels for every row)\n")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for m, r, steps, per in rows:
        every = [f for fr in per.values() for f in fr]
        dense, common, own = view(every, "dense"), view(every, "common"), average_frames(every)
        verdict = "–" if m == "floor" else (f"{floor_epe / dense['epe']:.2f}×" if dense["epe"] < floor_epe
                                             else "**below floor**")
        ms = "–" if m == "floor" else fmt(float(np.median([f["ms"] for f in every])), 1)
        scene_cells = [f"{fmt(view(per[n], 'dense')['epe'])} / {fmt(view(per[n], 'dense')['d1'])}" for n in names]
        print("| " + " | ".join([m, "–" if math.isnan(r) else f"{r:g}", steps, fmt(dense["epe"]), fmt(dense["d1"]),
                                 fmt(own["density"]), fmt(common["epe"]), verdict, ms, *scene_cells]) + " |")
    print("\nDense: a method's holes nearest-filled (census_pattern's, and a frame-only row's before its first "
          "frame). EPE on census_pattern px: on the pixels census_pattern answered in the same label. floor: one "
          "constant per label, the median of its valid ground truth. ms: median wall time per label (event "
          "images + network; frames read once per scene).")


if __name__ == "__main__":
    main()
