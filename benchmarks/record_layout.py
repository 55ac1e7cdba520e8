"""The 16-byte aligned event record against the packed 13-byte one it replaced, on the hot paths.

Both layouts run the same code in the same process: the old record is wrapped into an
``EventStream`` unchecked (the container's only layout check is at construction), and the readers
build their records with the module's ``EVENT_DTYPE`` swapped for the old one. Rounds alternate
(aligned, packed, aligned, …) so that load on a shared machine hits both alike. Printed per job:
median and best time of each layout and the ratio packed / aligned (> 1: the aligned record is
faster). Also shown: what ``torch.from_numpy`` costs for a field (a view now, a copy before).

Run from the repository root::

    .venv/bin/python benchmarks/record_layout.py                  # 5 M events, 1 thread
    .venv/bin/python benchmarks/record_layout.py --threads 2 --rounds 9
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numba
import numpy as np
import torch

from hybridstereo import cpu_info
from hybridstereo.events import EVENT_DTYPE, PACKED_EVENT_DTYPE, EventStream, refractory_filter
from hybridstereo.representations import (count_image, event_stack, paper_image, surface_of_active_events,
                                          time_surface, voxel_grid)

WIDTH, HEIGHT = 346, 260


def make_events(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return EventStream.from_arrays(x=rng.integers(0, WIDTH, n), y=rng.integers(0, HEIGHT, n),
                                   t=np.sort(rng.integers(0, 1_000_000, n)), p=rng.integers(0, 2, n),
                                   width=WIDTH, height=HEIGHT).events


def as_layout(events: np.ndarray, dtype: np.dtype) -> EventStream:
    out = np.empty(events.shape[0], dtype)
    for k in "xytp":
        out[k] = events[k]
    return EventStream._wrap(out, WIDTH, HEIGHT)  # unchecked: the packed record is no longer accepted


@contextmanager
def reader_dtype(dtype: np.dtype):
    """The readers build their records in ``dtype`` (the modules' global), restored afterwards."""
    from hybridstereo.io import _h5, _text

    saved = _h5.EVENT_DTYPE, _text.EVENT_DTYPE
    _h5.EVENT_DTYPE = _text.EVENT_DTYPE = dtype
    try:
        yield
    finally:
        _h5.EVENT_DTYPE, _text.EVENT_DTYPE = saved


def stream_jobs(n: int) -> dict:
    times = np.linspace(50_000, 1_000_000, 20).astype(np.int64)
    many = np.linspace(1_000, 1_000_000, 1000).astype(np.int64)
    return {
        "count_image": lambda s: count_image(s),
        "count_image, 20 bins of 50 ms": lambda s: count_image(s, times_us=times, window_us=50_000),
        "paper_image": lambda s: paper_image(s),
        "voxel_grid(B=5)": lambda s: voxel_grid(s, num_bins=5),
        "time_surface": lambda s: time_surface(s, tau_us=5_000.0),
        "surface_of_active_events": lambda s: surface_of_active_events(s),
        "event_stack(S=10)": lambda s: event_stack(s, num_stacks=10),
        "bin_bounds, 1000 bins": lambda s: s.bin_bounds(many, 10_000),
        "window, 100 x 50 ms": lambda s: [s.window(int(a), int(a) + 50_000) for a in many[::10]],
        "select_polarity(1)": lambda s: s.select_polarity(1),
        "concatenate(2 halves)": lambda s: EventStream.concatenate([s[: n // 2], s[n // 2:]]),
        "refractory_filter(1 ms)": lambda s: refractory_filter(s, refractory_us=1_000),
        "t to torch (view or copy)": lambda s: torch.from_numpy(np.array(s.t, copy=s.t.strides[0] % 8 != 0)),
    }


def file_jobs(folder: Path, stream: EventStream) -> dict:
    from hybridstereo.io import open as open_recording
    from hybridstereo.io.h5 import write_h5
    from hybridstereo.io.text import write_npz

    h5, npz = folder / "events.h5", folder / "events.npz"
    write_h5(h5, stream, compression=None)
    write_npz(npz, stream, compressed=False)
    starts = np.random.default_rng(1).integers(0, 900, 40) * 1000

    def h5_windows(_):
        with open_recording(h5) as rec:
            return [rec.events(rec.cameras[0], int(a), int(a) + 50_000) for a in starts]

    def npz_whole(_):
        with open_recording(npz) as rec:
            return rec.events(rec.cameras[0])

    return {"h5: 40 windows of 50 ms": h5_windows, "npz: whole file": npz_whole}


def measure(jobs: dict, inputs: dict, rounds: int, contexts: dict | None = None) -> dict:
    """``{job: {layout: [seconds]}}``, the layouts alternating within each round (first call is warm-up)."""
    out = {job: {name: [] for name in inputs} for job in jobs}
    for job, fn in jobs.items():
        for name, arg in inputs.items():  # warm-up: JIT compiles per record type, file caches
            with (contexts or {}).get(name, _nothing)():
                fn(arg)
        for _ in range(rounds):
            for name, arg in inputs.items():
                with (contexts or {}).get(name, _nothing)():
                    t0 = time.perf_counter()
                    fn(arg)
                    out[job][name].append(time.perf_counter() - t0)
    return out


@contextmanager
def _nothing():
    yield


def report(results: dict) -> None:
    print(f"{'job':<34} {'aligned 16 B ms':>16} {'packed 13 B ms':>16} {'packed/aligned':>15}")
    for job, by in results.items():
        a, p = statistics.median(by["aligned"]), statistics.median(by["packed"])
        print(f"{job:<34} {a * 1e3:8.2f} ({min(by['aligned']) * 1e3:6.2f}) "
              f"{p * 1e3:8.2f} ({min(by['packed']) * 1e3:6.2f}) {p / a:14.2f}x")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--events", type=int, default=5_000_000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-files", action="store_true", help="skip the reader jobs")
    args = ap.parse_args(argv)
    numba.set_num_threads(args.threads)
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    print(f"{args.events:,} events, {WIDTH}x{HEIGHT}, numba threads {args.threads}; medians (best) of "
          f"{args.rounds} alternating rounds")
    events = make_events(args.events)
    inputs = {"aligned": as_layout(events, EVENT_DTYPE), "packed": as_layout(events, PACKED_EVENT_DTYPE)}
    assert inputs["aligned"].events.itemsize == 16 and inputs["packed"].events.itemsize == 13
    assert np.array_equal(count_image(inputs["aligned"]), count_image(inputs["packed"]))
    report(measure(stream_jobs(args.events), inputs, args.rounds))
    if not args.no_files:
        with tempfile.TemporaryDirectory(prefix="record_layout_") as tmp:
            jobs = file_jobs(Path(tmp), inputs["aligned"])
            contexts = {"aligned": lambda: reader_dtype(EVENT_DTYPE), "packed": lambda: reader_dtype(PACKED_EVENT_DTYPE)}
            report(measure(jobs, {"aligned": None, "packed": None}, args.rounds, contexts))


if __name__ == "__main__":
    main()
