"""End-to-end latency of the classical-seeded network per disparity map, its census_pattern seed included.

Run (quiet machine, 2 cores as in the issue; OMP_WAIT_POLICY as scripts/env.sh sets it, PASSIVE: with ACTIVE
torch's idle threads spin beside ONNX Runtime's and ``auto`` keeps torch):

    .venv/bin/python benchmarks/seeded.py --threads 2 [--weights FILE]

One simulated ``indoor`` recording (346×260, projector at 60 Hz, 1 s, seed 0); for each of its last
``--labels`` label times, one map per call, timed in interleaved rounds (median ms). Rows: census_pattern
alone (``classical_hints`` at the known 60 Hz); the network alone on that seed (``predict`` with ``hints=``);
``predict`` on the event streams computing its own seed with ``f_mod=60`` ("cold": no bin's features held,
all T computed; "live": the previous label was asked for just before, as a live pipeline does, so its
T − 1 shared bins' features are held and one new bin pair is computed — the target: ≤ 150 ms on 2 AVX2
cores) and with the frequency estimated per call; and all labels in one call. The network rows run in
torch, in ONNX Runtime, and with ``runtime="auto"`` (its choice, measured and recorded in the warm-up).
ActiveEventNet on the same call pattern is the peer: the last column is each row over its ONNX Runtime row.
Weights: ``--weights``, else the shipped file, else a random network (the work does not depend on the weights).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hybridstereo import cpu_info
from hybridstereo.learned import (ActiveEventNetPlusSeeded, MissingWeightsError, classical_hints, clear_feature_cache,
                                  load_network, predict, prepare_for_inference)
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

    def seeded_call(runtime, live=False, **kw):
        """(untimed preparation or None, timed call); live: the previous label is asked for first."""
        def call(t):
            predict(sim.left, sim.right, model=seeded, times_us=t, window_us=window, runtime=runtime, **kw)
        return ((lambda t: call(t - window)) if live else None), call

    def on_seed(runtime):
        return lambda t: predict(sim.left, sim.right, model=seeded, times_us=t, window_us=window, runtime=runtime,
                                 hints=seeds[t][0], hint_confidence=seeds[t][1])

    def peer(runtime):
        return lambda t: predict(sim.left, sim.right, model=plain, times_us=t, window_us=window, runtime=runtime)

    # name → (untimed preparation or None, timed call); the seeded network's bin features are forgotten first
    rows = {
        "census_pattern seed (classical_hints)": (None, census),
        "seeded network on that seed, cold, torch": (None, on_seed("torch")),
        "seeded network on that seed, cold, onnxruntime": (None, on_seed("onnxruntime")),
        "seeded predict, seed included, cold, torch": seeded_call("torch", f_mod=60.0),
        "seeded predict, seed included, cold, onnxruntime": seeded_call("onnxruntime", f_mod=60.0),
        "seeded predict, seed included, cold, auto": seeded_call("auto", f_mod=60.0),
        "seeded predict, seed included, live, torch": seeded_call("torch", live=True, f_mod=60.0),
        "seeded predict, seed included, live, onnxruntime": seeded_call("onnxruntime", live=True, f_mod=60.0),
        "seeded predict, seed included, live, auto": seeded_call("auto", live=True, f_mod=60.0),
        "seeded predict, live, f_mod estimated per call, auto": seeded_call("auto", live=True),
        "ActiveEventNet predict (peer), torch": (None, peer("torch")),
        "ActiveEventNet predict (peer), onnxruntime": (None, peer("onnxruntime")),
    }
    for prepare, fn in rows.values():  # warm-up: Numba compilation, oneDNN primitive caches, ONNX export, auto's choice
        if prepare is not None:
            prepare(times[0])
        fn(times[0])
    timings = {name: [] for name in rows}
    for _ in range(args.rounds):
        for t in times:
            for name, (prepare, fn) in rows.items():
                clear_feature_cache(seeded)
                if prepare is not None:
                    prepare(t)
                t0 = time.perf_counter()
                fn(t)
                timings[name].append((time.perf_counter() - t0) * 1e3)
    for runtime in ("torch", "onnxruntime"):  # all labels in one call: one bin apart, one new bin pair per label
        name = f"seeded predict, {len(times)} labels in one call (per map), {runtime}"
        timings[name] = []
        for _ in range(args.rounds):
            clear_feature_cache(seeded)
            t0 = time.perf_counter()
            predict(sim.left, sim.right, model=seeded, times_us=times, window_us=window, f_mod=60.0, runtime=runtime)
            timings[name].append((time.perf_counter() - t0) * 1e3 / len(times))
    reference = statistics.median(timings["ActiveEventNet predict (peer), onnxruntime"])
    print(f"medians over {args.rounds} rounds x {len(times)} labels, one map per call")
    for name, values in timings.items():
        ms = statistics.median(values)
        print(f"  {name:<60s} {ms:8.1f} ms   {ms / reference:5.2f}x the peer in ONNX Runtime")


if __name__ == "__main__":
    main()
