"""Text import (``t x y p`` lines) beside ``np.loadtxt`` and the string-table parse it replaced.

Writes ``--events`` random events with :func:`hybridstereo.io.text.write_text` (µs and seconds),
then times, in one process, the median of ``--repeats`` reads of

* ``hybridstereo.io.open(path).events(...)`` (header, unit detection, checks, the stream);
* ``np.loadtxt(path, dtype=int64 | float64)`` alone (the peer: parsing only, no checks);
* the former parse, ``np.loadtxt(rows, dtype=str)`` then ``astype`` per column (before issue 18).

Run from the repository root::

    .venv/bin/python benchmarks/io_text.py                      # 1 M events
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from hybridstereo import EventStream, cpu_info
from hybridstereo.io import open as open_recording
from hybridstereo.io.text import write_text


def timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def string_table_parse(path: Path, t_is_float: bool):
    """The parse of hybridstereo ≤ 0.1: every value as a string first, then converted."""
    rows = [ln for ln in path.read_text().splitlines()[1:] if ln.strip()]
    table = np.loadtxt(rows, dtype=str, ndmin=2)
    t = table[:, 0].astype(np.float64 if t_is_float else np.int64)
    return t, table[:, 1].astype(np.float64), table[:, 2].astype(np.float64), table[:, 3].astype(np.float64)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--events", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    rng = np.random.default_rng(0)
    n = args.events
    stream = EventStream.from_arrays(x=rng.integers(0, 346, n), y=rng.integers(0, 260, n),
                                     t=np.sort(rng.integers(0, 10_000_000, n)), p=rng.integers(0, 2, n),
                                     width=346, height=260)
    print(f"{n:,} events; medians of {args.repeats} reads")
    with tempfile.TemporaryDirectory(prefix="io_text_") as tmp:
        for unit in ("us", "s"):
            path = Path(tmp) / f"events_{unit}.txt"
            write_text(path, stream, t_unit=unit)
            dtype = np.int64 if unit == "us" else np.float64

            def ours():
                with open_recording(path) as rec:
                    assert rec.events("events").equals(stream)

            rows = {
                "hybridstereo.io.open(...).events": timed(ours, args.repeats),
                f"np.loadtxt(dtype={np.dtype(dtype).name}) (peer)": timed(
                    lambda: np.loadtxt(path, dtype=dtype, skiprows=1), args.repeats),
                "former string-table parse": timed(lambda: string_table_parse(path, unit == "s"), 1),
            }
            peer = rows[f"np.loadtxt(dtype={np.dtype(dtype).name}) (peer)"]
            print(f"t in {unit} ({path.stat().st_size / 2**20:.0f} MiB):")
            for name, sec in rows.items():
                print(f"  {name:<40} {sec:7.2f} s  {n / sec / 1e6:6.2f} Mev/s  {sec / peer:5.2f}x the peer")


if __name__ == "__main__":
    main()
