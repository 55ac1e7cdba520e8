"""Compile, once at set-up, the Numba kernels the main job uses (they are cached on disk).

A fresh install compiles every kernel on first use: the first ``hybridstereo simulate --preset indoor
--duration 1`` took 52 s instead of 14 s on a 2-core AMD EPYC (``benchmarks/first_run.py``). Running
the demo once on a short simulated scene during set-up fills Numba's on-disk cache with the
signatures the simulator, the representations, the classical matchers and the learned heads use,
so the first real run starts warm.
"""

from __future__ import annotations

import tempfile
import time


def warm_up(*, duration_s: float = 0.15) -> float:
    """Run the demo on ``duration_s`` of simulated data in a temporary folder; returns the seconds taken."""
    from ._demo import run_demo

    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="hybridstereo-warmup-") as tmp:
        run_demo(tmp, duration_s=duration_s, log=lambda *args: None)
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"[setup] compiled and cached the main job's kernels in {warm_up():.0f} s")
