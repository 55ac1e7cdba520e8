"""End-to-end latency of the classical-seeded network per disparity map, its census_pattern seed included.

Run (quiet machine, 2 cores as in the issue; OMP_WAIT_POLICY as scripts/env.sh sets it, PASSIVE: with ACTIVE
torch's idle threads spin beside ONNX Runtime's and ``auto`` keeps torch):

    .venv/bin/python benchmarks/seeded.py --threads 2 [--weights FILE]

One simulated ``indoor`` recording (346×260, projector at 60 Hz, 1 s, seed 0); for each of its last
``--labels`` label times, one map per call, as a live pipeline asks for it. Rows, timed in interleaved
rounds (median ms): census_pattern alone (``classical_hints`` at the known 60 Hz), the network alone on
that seed (``predict`` with ``hints=``), and ``predict`` on the event streams computing its own seed
with ``f_mod=60`` (the target: ≤ 150 ms on 2 AVX2 cores) and with the frequency estimated per call; and
all labels in one call, where the network streams (one features pass per new bin). The network rows run
once in torch and once in ONNX Runtime, and once with ``runtime="auto"`` (its choice, measured and recorded
in the warm-up). Also ActiveEventNet on the same call pattern, as the peer. Weights: ``--weights``,
else the shipped file, else a random network (the work does not depend on the weights).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hybridstereo import cpu_info
from hybridstereo.learned import (ActiveEventNetPlusSeeded, MissingWeightsError, classical_hints, load_network,
                                  predict, prepare_for_inference)
from hybridstereo.sim import SimulationSettings, simulate_sequence


def _network(name, weights):
    try:
        return load_network(name, weights)
    except MissingWeightsError:
        print(f"{name}: no shipped weights, timing a random network")
        return ActiveEventNetPlusSeeded(max_disp=96) if name.endswith("seeded") else None


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--labels", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--weights", default=None, help="seeded network weights (default: shipped)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"# CPU: {cpu_info().describe()}")
    print(f"torch {torch.__version__}, {args.threads} threads, fp32, 346x260 (padded 352x272)")
    sim = simulate_sequence(SimulationSettings.from_preset("indoor", duration_s=1.0, seed=0))
    window = int(sim.label_times_us[1] - sim.label_times_us[0])
    times = [int(t) for t in sim.label_times_us[-args.labels:]]
    seeded = prepare_for_inference(_network("activeeventnet_plus_seeded", args.weights))
    plain = prepare_for_inference(load_network("activeeventnet"))

    def census(t):
        return classical_hints(sim.left, sim.right, t, window, method="census_pattern", max_disp=96, f_mod=60.0)

    seeds = {t: census(t) for t in times}
    def seeded_call(runtime, **kw):
        return lambda t: predict(sim.left, sim.right, model=seeded, times_us=t, window_us=window, runtime=runtime, **kw)

    rows = {
        "census_pattern seed (classical_hints)": lambda t: census(t),
        "seeded network on that seed, torch": lambda t: seeded_call("torch", hints=seeds[t][0],
                                                                    hint_confidence=seeds[t][1])(t),
        "seeded network on that seed, onnxruntime": lambda t: seeded_call("onnxruntime", hints=seeds[t][0],
                                                                          hint_confidence=seeds[t][1])(t),
        "seeded predict, seed included, torch": seeded_call("torch", f_mod=60.0),
        "seeded predict, seed included, onnxruntime": seeded_call("onnxruntime", f_mod=60.0),
        "seeded predict, seed included, auto": seeded_call("auto", f_mod=60.0),
        "seeded predict, f_mod estimated per call": seeded_call("auto"),
        "ActiveEventNet predict (peer), torch": lambda t: predict(sim.left, sim.right, model=plain, times_us=t,
                                                                  window_us=window, runtime="torch"),
        "ActiveEventNet predict (peer), onnxruntime": lambda t: predict(sim.left, sim.right, model=plain, times_us=t,
                                                                        window_us=window, runtime="onnxruntime"),
    }
    for fn in rows.values():  # warm-up: Numba compilation, oneDNN primitive caches, ONNX export, auto's choice
        fn(times[0])
    one_call = []  # all labels in one call: they are one bin apart, so the network streams its features
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        predict(sim.left, sim.right, model=seeded, times_us=times, window_us=window, f_mod=60.0, runtime="torch")
        one_call.append((time.perf_counter() - t0) * 1e3 / len(times))
    timings = {name: [] for name in rows}
    for _ in range(args.rounds):
        for t in times:
            for name, fn in rows.items():
                t0 = time.perf_counter()
                fn(t)
                timings[name].append((time.perf_counter() - t0) * 1e3)
    reference = statistics.median(timings["seeded predict, seed included, torch"])
    print(f"medians over {args.rounds} rounds x {len(times)} labels, one map per call")
    timings[f"seeded predict, {len(times)} labels in one call (per map, streaming, torch)"] = one_call
    for name, values in timings.items():
        ms = statistics.median(values)
        print(f"  {name:<58s} {ms:8.1f} ms   {ms / reference:5.2f}x seeded predict (torch)")


if __name__ == "__main__":
    main()
