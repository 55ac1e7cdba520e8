"""Depth on demand at arbitrary timestamps from a live-style event feed.

    python examples/streaming.py [--method census_pattern] [--duration 1.0] [--requests 12]

The simulator plays the part of a live stereo camera: it produces events in blocks
of 5 ms, which are pushed into two bounded :class:`~hybridstereo.events.EventBuffer`.
Depth requests arrive at random times; each is answered as soon as the feed has passed
its timestamp, from the bin ``[t − window, t)`` (plus the history the method reads).
Printed per request: answered fraction, median depth, and the event-to-depth latency
(from the moment the last event used was available to the disparity being out).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hybridstereo.evaluation import METHOD_NAMES, make_method
from hybridstereo.events import EventBuffer
from hybridstereo.geometry import disparity_to_depth
from hybridstereo.sim import SimulationSettings, Simulator


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--method", default="census_pattern", choices=METHOD_NAMES)
    parser.add_argument("--preset", default="indoor")
    parser.add_argument("--duration", type=float, default=1.0, help="seconds of live feed")
    parser.add_argument("--window-ms", type=float, default=50.0)
    parser.add_argument("--requests", type=int, default=12, help="depth requests at random times")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    settings = SimulationSettings.from_preset(args.preset, duration_s=args.duration, seed=args.seed)
    simulator = Simulator(settings)
    method = make_method(args.method)
    window_us = int(args.window_ms * 1000)
    history_us = max(method.num_bins * window_us, window_us + method.history_us)
    buffers = {side: EventBuffer(simulator.width, simulator.height, span_us=history_us + window_us)
               for side in ("left", "right")}
    rng = np.random.default_rng(args.seed)
    requests = sorted(rng.integers(history_us, int(args.duration * 1e6), args.requests).tolist())
    meta = {"projector_frequency_hz": settings.projector.f_mod_hz}
    rig = settings.rig
    latencies = []
    for chunk in simulator.chunks(settings.sampling.block_us):
        buffers["left"].push(chunk.left)
        buffers["right"].push(chunk.right)
        arrived = time.perf_counter()  # the chunk's events are available from now on
        while requests and requests[0] <= simulator.t_us:  # all events before t are in
            t = requests.pop(0)
            first = max(0, t - history_us)
            disparity = method.run(buffers["left"].window(first, t), buffers["right"].window(first, t), t,
                                   window_us, meta)
            latency_ms = (time.perf_counter() - arrived) * 1e3
            latencies.append(latency_ms)
            depth_m = disparity_to_depth(disparity, focal_px=rig.focal_px, baseline_m=rig.baseline_m)
            valid = np.isfinite(depth_m)
            print(f"t = {t / 1e6:7.4f} s: {valid.mean():6.1%} answered, median depth "
                  f"{np.nanmedian(depth_m) if valid.any() else float('nan'):.2f} m, latency {latency_ms:7.1f} ms")
    print(f"{args.method}: median event-to-depth latency {np.median(latencies):.1f} ms over {len(latencies)} "
          f"requests (buffers held ≤ {history_us + window_us} µs of events)")


if __name__ == "__main__":
    main()
