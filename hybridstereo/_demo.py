"""The main job: simulate active stereo events, run both tracks, write tables, figures and a report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ._atomic import atomic_output

#: Scenes of the demo: the same room with the projector on and off (DESIGN §8: structured light
#: is the largest single effect in slow or static scenes).
DEMO_SCENES = (("indoor", True), ("indoor", False))


def _simulate(data_dir: Path, duration_s: float, seed: int, log) -> None:
    from .sim import SimulationSettings, sequence_name, write_sequence

    for preset, projector in DEMO_SCENES:
        settings = SimulationSettings.from_preset(preset, duration_s=duration_s, projector=projector, seed=seed)
        seq_dir = data_dir / "test" / sequence_name(settings)
        if seq_dir.is_dir():
            log(f"[demo]   reusing {seq_dir}")
            continue
        stats = write_sequence(settings, seq_dir)
        log(f"[demo]   wrote {seq_dir.name}: {stats['left_events_per_s'] / 1e6:.2f} / "
            f"{stats['right_events_per_s'] / 1e6:.2f} Mev/s (left / right)")


def _representations_panel(seq_dir: Path, out: Path) -> None:
    from .io.dataset import open_sequence
    from .representations import (count_image, normalize_to_uint8, paper_image, time_surface,
                                  to_single_channel, voxel_grid)
    from .viz import colorize_disparity, colorize_events, save_panel

    seq = open_sequence(seq_dir)
    t = int(seq.label_times_us[-1])
    window = int(np.median(np.diff(seq.label_times_us)))
    left = seq.events("left", t - window, t)
    bins = dict(times_us=[t], window_us=window)
    gt = seq.disparity(len(seq) - 1)
    save_panel(out / "representations.png", [
        {"image": colorize_events(count_image(left, **bins)[0]), "title": "event image (ON red, OFF blue)"},
        {"image": normalize_to_uint8(paper_image(left, **bins, normalize=False)[0].mean(axis=0)),
         "title": "paper input (grey)"},
        {"image": normalize_to_uint8(to_single_channel(voxel_grid(left, num_bins=5, **bins)[0], mode="abs_sum")),
         "title": "voxel grid |sum|"},
        {"image": normalize_to_uint8(time_surface(left, tau_us=window // 3, **bins)[0].max(axis=0)),
         "title": "time surface"},
        {"image": colorize_disparity(gt, max_disp=float(np.nanmax(gt))), "title": "ground-truth disparity"},
    ], ncols=5)


def _methods(log) -> list:
    from .evaluation import make_method
    from .learned import MissingWeightsError

    methods = [make_method(name) for name in ("sgbm", "sgm_recon", "census", "census_pattern")]
    for name in ("activeeventnet", "activeeventnet_plus", "activeeventnet_guided", "activeeventnet_plus_guided",
                 "activeeventnet_plus_seeded"):
        try:
            methods.append(make_method(name))
        except MissingWeightsError as exc:
            log(f"[demo]   {name} skipped: {exc}")
    return methods


def run_demo(out_dir, *, duration_s: float = 0.4, seed: int = 0, log=print) -> list[dict]:
    """Run the demo into ``out_dir``.

    Writes ``data/test/<sequence>/`` (simulated, DESIGN §3 layout), ``representations.png``,
    ``figures/*.png`` (events, ground truth, each method, error maps), ``results.csv``,
    ``results.md`` and ``report.md``. Rerunning reuses the simulated data and finished results.

    Returns
    -------
    list of dict
        One row per (sequence, method) with the metrics of :func:`hybridstereo.metrics.evaluate`.
    """
    import torch
    from tqdm import tqdm

    from .evaluation import EvalSettings, FigureCollector, find_sequences, run_evaluation, write_reports

    out = Path(out_dir)
    data = out / "data"
    log(f"[demo] 1/4 simulating {len(DEMO_SCENES)} sequences of {duration_s:g} s (DAVIS346 rig, 60 Hz dot projector)")
    _simulate(data, duration_s, seed, log)
    sequences = find_sequences(data, split="test")
    log("[demo] 2/4 event representations of the last bin")
    _representations_panel(data / sequences[0][0], out)
    log("[demo] 3/4 classical and learned methods on every label")
    methods = _methods(log)
    settings = EvalSettings()
    n_labels = max(1, int(round(duration_s * 20)))
    figures = FigureCollector(out / "figures", (n_labels - 1,))
    rows = run_evaluation(sequences, methods, out, settings, on_prediction=figures,
                          progress=lambda work: tqdm(work, desc="sequence × method", unit="run"))
    figures.write()
    log("[demo] 4/4 tables and report")
    csv_path, md_path = write_reports(rows, out, device="cpu", threads=torch.get_num_threads(),
                                      max_disp=settings.max_disp)
    summary = {(r["sequence"], r["method"]): r for r in rows}
    lines = ["# hybridstereo demo", "",
             f"Simulated: {', '.join(name for name, _, _ in sequences)} ({duration_s:g} s each, labels at 20 Hz, "
             "bins of 50 ms ending at each label).", "",
             "Figures: `representations.png`, `figures/`. Full tables: `results.md`, `results.csv`.", ""]
    lines += md_path.read_text().splitlines()[2:]
    metrics = {f"{s}:{m}": {k: r[k] for k in ("epe", "rmse", "d1", "bad1", "bad2", "bad3", "density", "ms")}
               for (s, m), r in summary.items()}
    for name, text in (("report.md", "\n".join(lines) + "\n"), ("metrics.json", json.dumps(metrics, indent=2))):
        with atomic_output(out / name, overwrite=True) as tmp:
            tmp.write_text(text)
    for r in rows:
        log(f"[demo] {r['sequence']:<38} {r['method']:<20} EPE {r['epe']:.3f} px  D1 {r['d1']:.3f}  "
            f"density {r['density']:.3f}  {r['ms']:.1f} ms")
    log(f"[demo] wrote {out / 'report.md'}")
    return rows
