"""Throughput of the event representations beside tonic and a NumPy baseline.

Run (a quiet machine gives the meaningful numbers; timings are medians after a
JIT warm-up, all peers in the same process)::

    .venv/bin/python benchmarks/representations.py                 # 5 M events, 1 and 2 threads
    .venv/bin/python benchmarks/representations.py --threads 1 2 4 --repeats 9

Input: ``--events`` synthetic events (seeded) spread uniformly over the
346x260 sensor and over one second, time-sorted, polarity uint8 0/1. Every
representation is built once for the whole stream (one window), as each peer
does with the settings shown. Output: one line per method and thread count
with the median time, million events per second (Mev/s) and its ratio to the
peer of the same representation, then the issue's bars. Also measured: how the
kernels should read the 16-byte structured records (directly, as strided field
views, or after copying the fields); ``benchmarks/record_layout.py`` compares the
record with the packed 13-byte one it replaced.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import NamedTuple

import numba
import numpy as np
from numba import njit

from hybridstereo import cpu_info
from hybridstereo.events import EventStream
from hybridstereo.representations import (
    binary_image,
    count_image,
    event_stack,
    paper_image,
    surface_of_active_events,
    time_surface,
    voxel_grid,
)

WIDTH, HEIGHT = 346, 260
TAU_US = 5_000.0
NUM_BINS = 5


def make_stream(n: int, seed: int) -> EventStream:
    rng = np.random.default_rng(seed)
    return EventStream.from_arrays(
        x=rng.integers(0, WIDTH, n), y=rng.integers(0, HEIGHT, n),
        t=np.sort(rng.integers(0, 1_000_000, n)), p=rng.integers(0, 2, n).astype(np.uint8),
        width=WIDTH, height=HEIGHT,
    )


class Timing(NamedTuple):
    median: float  # seconds
    best: float  # fastest run, printed beside the median (telling on a loaded machine)


def timed(func, repeats: int, setup=None) -> Timing:
    """Wall times of ``func(setup())`` (setup, e.g. a copy, is not timed)."""
    times = []
    for _ in range(repeats):
        arg = setup() if setup else None
        t0 = time.perf_counter()
        func(arg)
        times.append(time.perf_counter() - t0)
    return Timing(statistics.median(times), min(times))


# ----------------------------------------------------------------------------- record access
@njit(nogil=True)
def _count_records(ev, out):
    for i in range(ev.shape[0]):
        e = ev[i]
        out[e.p, e.y, e.x] += np.float32(1.0)


@njit(nogil=True)
def _count_fields(x, y, p, out):
    for i in range(x.shape[0]):
        out[p[i], y[i], x[i]] += np.float32(1.0)


def access_patterns(stream: EventStream, repeats: int) -> list[tuple[str, float]]:
    ev = stream.events
    n = len(stream)
    variants = {
        "records read in the kernel": lambda out: _count_records(ev, out),
        "strided field views": lambda out: _count_fields(ev["x"], ev["y"], ev["p"], out),
        "fields copied, then kernel": lambda out: _count_fields(
            np.ascontiguousarray(ev["x"]), np.ascontiguousarray(ev["y"]), np.ascontiguousarray(ev["p"]), out),
    }
    rows = []
    for name, f in variants.items():
        f(np.zeros((2, HEIGHT, WIDTH), np.float32))  # compile
        sec = timed(f, repeats, setup=lambda: np.zeros((2, HEIGHT, WIDTH), np.float32)).median
        rows.append((name, n / sec / 1e6))
    return rows


# ----------------------------------------------------------------------------- peers
def numpy_bincount(stream: EventStream) -> np.ndarray:
    ev = stream.events
    flat = (ev["p"].astype(np.int64) * HEIGHT + ev["y"]) * WIDTH + ev["x"]
    return np.bincount(flat, minlength=2 * HEIGHT * WIDTH).reshape(2, HEIGHT, WIDTH).astype(np.float32)


def tonic_peers(stream: EventStream):
    """tonic transforms and a fresh tonic-style structured copy per call (tonic mutates p)."""
    import tonic.transforms as T

    dtype = np.dtype([("x", "<i2"), ("y", "<i2"), ("t", "<i8"), ("p", "<i1")])
    arr = np.empty(len(stream), dtype)
    for f in ("x", "y", "t", "p"):
        arr[f] = stream.events[f]
    sensor = (WIDTH, HEIGHT, 2)
    span = int(arr["t"][-1] - arr["t"][0]) + 1
    # event_count=n: one frame of all events (n_time_bins=1 drops the event at t_max)
    to_frame = T.ToFrame(sensor_size=sensor, event_count=len(arr))
    to_voxel = T.ToVoxelGrid(sensor_size=sensor, n_time_bins=NUM_BINS)
    to_surface = T.ToTimesurface(sensor_size=sensor, dt=span, tau=TAU_US)
    return arr, {"ToFrame": to_frame, "ToVoxelGrid": to_voxel, "ToTimesurface": to_surface}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--events", type=int, default=5_000_000)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--tonic-repeats", type=int, default=3, help="tonic is slow; fewer runs suffice")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only

    stream = make_stream(args.events, args.seed)
    n = len(stream)
    print(f"{n:,} events, {WIDTH}x{HEIGHT}, one window; numba {numba.__version__}, "
          f"max threads {numba.config.NUMBA_NUM_THREADS}; medians of {args.repeats} runs")

    ours = {
        "count_image": lambda _: count_image(stream),
        "binary_image": lambda _: binary_image(stream),
        "paper_image": lambda _: paper_image(stream),
        f"voxel_grid(B={NUM_BINS})": lambda _: voxel_grid(stream, num_bins=NUM_BINS),
        "time_surface": lambda _: time_surface(stream, tau_us=TAU_US),
        "surface_of_active_events": lambda _: surface_of_active_events(stream),
        "event_stack(S=10)": lambda _: event_stack(stream, num_stacks=10),
    }
    peer_of = {"count_image": "ToFrame", f"voxel_grid(B={NUM_BINS})": "ToVoxelGrid", "time_surface": "ToTimesurface"}

    rows = []
    base_sec = timed(lambda _: numpy_bincount(stream), args.repeats)
    rows.append(("numpy bincount count image", 1, base_sec))
    arr, tonic = tonic_peers(stream)
    peer_sec = {}
    for name, transform in tonic.items():
        peer_sec[name] = timed(transform, args.tonic_repeats, setup=arr.copy)
        rows.append((f"tonic {name}", 1, peer_sec[name]))

    ours_sec = {}
    before = numba.get_num_threads()
    for threads in args.threads:
        if threads > numba.config.NUMBA_NUM_THREADS:
            print(f"skipping {threads} threads (numba allows {numba.config.NUMBA_NUM_THREADS})")
            continue
        numba.set_num_threads(threads)
        for name, f in ours.items():
            f(None)  # JIT warm-up (and first-touch of the cache) for this thread count
            ours_sec[name, threads] = timed(f, args.repeats)
            rows.append((name, threads, ours_sec[name, threads]))
        # batched: 20 bins of 50 ms in one call
        times = np.arange(1, 21) * 50_000
        f = lambda _: count_image(stream, times_us=times, window_us=50_000)
        f(None)
        rows.append(("count_image, 20 bins of 50 ms", threads, timed(f, args.repeats)))
    numba.set_num_threads(before)

    print(f"\n{'method':34s} {'thr':>3s} {'median ms':>10s} {'Mev/s':>8s} {'best Mev/s':>10s}  median ratio")
    for name, threads, tm in rows:
        ratio = ""
        if name in peer_of:
            ratio = f"{peer_sec[peer_of[name]].median / tm.median:6.1f}x tonic {peer_of[name]}"
        if name == "count_image":
            ratio += f", {base_sec.median / tm.median:.1f}x numpy bincount"
        print(f"{name:34s} {threads:3d} {tm.median * 1e3:10.2f} {n / tm.median / 1e6:8.1f} "
              f"{n / tm.best / 1e6:10.1f}  {ratio}")

    frame = tonic["ToFrame"](arr.copy())[0]
    print(f"\ncount_image equals tonic ToFrame on these events: {np.array_equal(count_image(stream), frame)}")

    print("\nrecord access for a count kernel (1 thread):")
    numba.set_num_threads(1)
    for name, mevs in access_patterns(stream, args.repeats):
        print(f"  {name:32s} {mevs:8.1f} Mev/s")
    numba.set_num_threads(before)

    if ("count_image", 1) in ours_sec:
        c1 = ours_sec["count_image", 1].median
        vx = ours_sec[f"voxel_grid(B={NUM_BINS})", 1].median
        ts = ours_sec["time_surface", 1].median
        print("\nbars (one thread, medians):")
        print(f"  count image >= 300 Mev/s: {n / c1 / 1e6:.0f} Mev/s")
        print(f"  count image >= 15x tonic ToFrame: {peer_sec['ToFrame'].median / c1:.1f}x")
        print(f"  voxel grid >= 5x tonic ToVoxelGrid: {peer_sec['ToVoxelGrid'].median / vx:.1f}x")
        print(f"  time surface >= 5x tonic ToTimesurface: {peer_sec['ToTimesurface'].median / ts:.1f}x")


if __name__ == "__main__":
    main()
