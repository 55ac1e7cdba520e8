"""The main job: stereo events with known disparity → representations → matchers → metrics, PNGs, report."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .classical import census_sgm
from .metrics import evaluate
from .representations import count_image, normalize_to_uint8, paper_image, time_surface, to_single_channel, voxel_grid
from .synthetic import blinking_dot_pair, slanted_plane_disparity
from .viz import colorize_disparity, colorize_events, error_map, save_panel

_MAX_DISP = 64


def _grey(image: np.ndarray) -> np.ndarray:
    return normalize_to_uint8(image)


def run_demo(out_dir, *, seed: int = 0, log=print) -> dict:
    """Run the demo and write ``representations.png``, ``disparity.png``, ``metrics.json``, ``report.md``.

    Returns
    -------
    dict
        Metrics per method (keys of :func:`hybridstereo.metrics.evaluate`, plus ``ms``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_us, window_us = 50_000, 50_000

    log("[demo] 1/4 stereo events of a blinking dot pattern on a slanted plane (known disparity)")
    disparity = slanted_plane_disparity(260, 346, d0=12.0, dx=0.03, dy=0.01)
    left, right, gt = blinking_dot_pair(disparity, duration_us=t_us, noise_hz=2.0, rng=seed)

    log("[demo] 2/4 representations of the 50 ms bin")
    bins = dict(times_us=[t_us], window_us=window_us)
    counts_left = count_image(left, **bins)[0]
    reps = [
        {"image": colorize_events(counts_left), "title": "events (ON red, OFF blue)"},
        {"image": _grey(paper_image(left, **bins, normalize=False)[0].mean(axis=0)), "title": "paper image (grey)"},
        {"image": _grey(to_single_channel(voxel_grid(left, num_bins=5, **bins)[0], mode="abs_sum")),
         "title": "voxel grid |sum|"},
        {"image": _grey(time_surface(left, tau_us=10_000, **bins)[0].max(axis=0)), "title": "time surface"},
    ]
    save_panel(out / "representations.png", reps, ncols=2)

    log("[demo] 3/4 census SGM on the count images")
    left_img = to_single_channel(counts_left[None])[0]
    right_img = to_single_channel(count_image(right, **bins))[0]
    census_sgm(left_img, right_img, max_disp=_MAX_DISP)  # compile the Numba kernels once
    start = time.perf_counter()
    pred = census_sgm(left_img, right_img, max_disp=_MAX_DISP)
    ms = (time.perf_counter() - start) * 1e3
    results = {"census_sgm": {**evaluate(pred, gt, max_disp=192), "ms": ms}}

    log("[demo] 4/4 metrics and figures")
    save_panel(out / "disparity.png", [
        {"image": colorize_disparity(gt, max_disp=_MAX_DISP), "title": "ground truth (dots)"},
        {"image": colorize_disparity(pred, max_disp=_MAX_DISP), "title": "census SGM"},
        {"image": error_map(pred, gt), "title": "error (KITTI colours)"},
    ])
    (out / "metrics.json").write_text(json.dumps(results, indent=2))
    lines = ["# hybridstereo demo", "",
             f"Scene: blinking dots (60 Hz) on a slanted plane, d = {np.nanmin(gt):.1f}–{np.nanmax(gt):.1f} px, "
             f"{len(left)} / {len(right)} events (left / right) in one {window_us / 1000:.0f} ms bin.", "",
             "| method | EPE px | RMSE px | D1-all | >1px | density | ms |", "|---|---|---|---|---|---|---|"]
    for name, m in results.items():
        lines.append(f"| {name} | {m['epe']:.3f} | {m['rmse']:.3f} | {m['d1']:.3f} | {m['bad1']:.3f} | "
                     f"{m['density']:.3f} | {m['ms']:.1f} |")
    lines += ["", "Figures: `representations.png`, `disparity.png`. Errors over answered pixels with valid gt."]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    for name, m in results.items():
        log(f"[demo] {name}: EPE {m['epe']:.3f} px, D1 {m['d1']:.3f}, density {m['density']:.3f}, {m['ms']:.1f} ms")
    log(f"[demo] wrote {out}/report.md")
    return results
