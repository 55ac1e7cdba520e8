"""First-run (cold Numba cache) vs warm time of the main commands, each in a fresh process.

    .venv/bin/python benchmarks/first_run.py [--repeats 2]

Cold = an empty ``NUMBA_CACHE_DIR``; "after warm-up" = that cache after ``python -m hybridstereo._warmup``
(what set-up runs); warm = a second run on the same cache. Prints wall seconds (median of repeats).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from hybridstereo import cpu_info


def _timed(args: list[str], cache: str, cwd: str) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "MPLBACKEND": "Agg"}
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--demo", action="store_true", help="also time the demo (minutes)")
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}", flush=True)
    commands = {"simulate indoor 1 s": lambda out: ["hybridstereo", "simulate", "--preset", "indoor", "--duration", "1",
                                                    "--out", out, "--overwrite"]}
    if args.demo:
        commands["demo"] = lambda out: ["hybridstereo", "demo", "--out", out]
    results = {name: {"cold": [], "after warm-up": [], "warm": []} for name in commands}
    for _ in range(args.repeats):
        for name, command in commands.items():
            with tempfile.TemporaryDirectory() as tmp:
                cold, primed = os.path.join(tmp, "cold"), os.path.join(tmp, "primed")
                results[name]["cold"].append(_timed(command(os.path.join(tmp, "a")), cold, tmp))
                _timed(["hybridstereo._warmup"], primed, tmp)
                results[name]["after warm-up"].append(_timed(command(os.path.join(tmp, "b")), primed, tmp))
                results[name]["warm"].append(_timed(command(os.path.join(tmp, "c")), primed, tmp))
    print("| command | cold s | after set-up warm-up s | warm s | cold / warm | after warm-up / warm |")
    print("|---|---|---|---|---|---|")
    for name, r in results.items():
        cold, primed, warm = (statistics.median(r[k]) for k in ("cold", "after warm-up", "warm"))
        print(f"| {name} | {cold:.1f} | {primed:.1f} | {warm:.1f} | {cold / warm:.2f} | {primed / warm:.2f} |")


if __name__ == "__main__":
    main()
