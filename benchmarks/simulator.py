"""Simulator speed and event rates: every preset on the DAVIS346 rig, and adaptive vs uniform sampling.

Run (after one warm-up that compiles/loads the Numba kernels)::

    NUMBA_NUM_THREADS=2 taskset -c 0,1 python benchmarks/simulator.py              # all presets, 1 s each
    python benchmarks/simulator.py --presets indoor --duration 1 --repeats 3

Bar (issue 4): 1 s of stereo 346×260 ``indoor`` in ≤ 20 s wall on 2 cores, with per-camera event
rates within what real DAVIS346 recordings show (≈ 0.1–10 M events/s). The peer is the same
simulator forced to sample the scene uniformly at ``200 · 2^depth`` Hz (what a fixed-rate simulator
needs to bound the same log-intensity step everywhere); it runs on a short window.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from hybridstereo import cpu_info


def _run(settings):
    from hybridstereo.sim import simulate_sequence

    t0 = time.perf_counter()
    result = simulate_sequence(settings)
    return time.perf_counter() - t0, result.stats


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="*", default=None, help="presets (default: all)")
    parser.add_argument("--duration", type=float, default=1.0, help="simulated seconds of indoor (default 1)")
    parser.add_argument("--other-duration", type=float, default=0.25,
                        help="simulated seconds of the other presets (default 0.25; high-speed is slow)")
    parser.add_argument("--repeats", type=int, default=1, help="timed runs per preset; the median is reported")
    parser.add_argument("--peer-duration", type=float, default=0.05, help="window of the uniform-sampling peer")
    parser.add_argument("--peer-depth", type=int, default=5, help="uniform rate = 200·2^depth Hz (default 6.4 kHz)")
    parser.add_argument("--projector", choices=("on", "off"), default="on")
    args = parser.parse_args(argv)
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only

    import numba

    from hybridstereo.sim import PRESETS, SamplingSettings, SimulationSettings

    presets = args.presets or list(PRESETS)
    print(f"numba threads {numba.get_num_threads()}, cpus visible {len(os.sched_getaffinity(0))}; "
          f"indoor {args.duration} s, others {args.other_duration} s, 346x260 stereo, projector {args.projector}")
    warm = SimulationSettings.from_preset("indoor", duration_s=0.01)
    _run(warm)  # compile / load the kernels
    print(f"{'preset':<13}{'wall s':>8}{'s per s':>11}{'left Mev/s':>11}{'right Mev/s':>12}"
          f"{'geom Hz':>9}{'steps Hz':>9}{'dropped L/R':>14}{'max step/C':>11}")
    for preset in presets:
        duration = args.duration if preset == "indoor" else args.other_duration
        s = SimulationSettings.from_preset(preset, duration_s=duration, projector=args.projector == "on")
        walls, stats = [], None
        for _ in range(args.repeats):
            wall, stats = _run(s)
            walls.append(wall)
        wall = statistics.median(walls)
        c = s.camera.contrast_threshold
        print(f"{preset:<13}{wall:>8.2f}{wall / duration:>11.2f}{stats['left_events_per_s'] / 1e6:>11.2f}"
              f"{stats['right_events_per_s'] / 1e6:>12.2f}{stats['geometry_rate_hz']:>9.0f}"
              f"{stats['step_rate_hz']:>9.0f}{stats['left_dropped']:>7}/{stats['right_dropped']:<6}"
              f"{stats['max_log_step'] / c:>11.2f}", flush=True)
    # peer: uniform sampling on a short window of indoor
    base = SimulationSettings.from_preset("indoor", duration_s=args.peer_duration)
    uniform = base.replace(sampling=SamplingSettings(max_log_step=1e-9, max_depth=args.peer_depth,
                                                     outlier_fraction=0.0))
    wa, sa = _run(base)
    wu, su = _run(uniform)
    print(f"indoor {args.peer_duration} s: adaptive {wa:.2f} s at {sa['geometry_rate_hz']:.0f} Hz vs uniform "
          f"{wu:.2f} s at {su['geometry_rate_hz']:.0f} Hz -> {wu / wa:.1f}x faster; events "
          f"{sa['left_events']} vs {su['left_events']} (left)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
