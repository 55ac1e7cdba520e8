"""Benchmark: a 100 M-event DSEC events.h5 — random 50 ms windows and peak memory of a full windowed read.

Builds the file in a temporary folder (deleted afterwards), then prints

* the median / 90th-percentile time of random 50 ms windows read through
  ``hybridstereo.io.open(...).events(camera, a, a + 50 ms)`` (bar: median < 50 ms), next to
  a raw h5py peer reading the same slices through ``ms_to_idx`` with no checks;
* the peak resident memory (VmHWM) of a fresh subprocess that reads the whole file
  window by window (bar: < 1 GB), with its baseline after imports.

Run from the repository root on a quiet machine::

    .venv/bin/python benchmarks/io_h5.py                 # 100 M events, Blosc/zstd
    .venv/bin/python benchmarks/io_h5.py --events 20_000_000 --compression none
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hybridstereo import cpu_info


def vm_hwm_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def build(path: Path, n_events: int, rate_mev_s: float, compression, seed: int = 0) -> int:
    from hybridstereo import EventStream
    from hybridstereo.io.h5 import H5EventWriter

    rng = np.random.default_rng(seed)
    chunk = 2_000_000
    duration_us = int(n_events / rate_mev_s)
    t0 = time.perf_counter()
    with H5EventWriter(path, width=346, height=260, compression=compression) as w:
        for a in range(0, n_events, chunk):
            n = min(chunk, n_events - a)
            lo = duration_us * a // n_events
            hi = duration_us * (a + n) // n_events
            t = np.sort(rng.integers(lo, max(hi, lo + 1), n))
            s = EventStream.from_arrays(x=rng.integers(0, 346, n), y=rng.integers(0, 260, n), t=t,
                                        p=rng.integers(0, 2, n), width=346, height=260)
            w.append(s)
    dt = time.perf_counter() - t0
    print(f"built {n_events / 1e6:.0f} M events ({duration_us / 1e6:.1f} s at {rate_mev_s:.1f} Mev/s, "
          f"compression={compression}) in {dt:.1f} s; file {path.stat().st_size / 2**20:.0f} MiB")
    return duration_us


def time_windows(path: Path, duration_us: int, window_us: int, repeats: int, seed: int = 1) -> None:
    import h5py
    import hdf5plugin  # noqa: F401

    from hybridstereo.io import open as open_recording

    rng = np.random.default_rng(seed)
    # ms-aligned starts (the peer's ms_to_idx slice is then exact); the peer gets its own windows, because
    # HDF5 shares the chunk cache between two handles of one file and re-reading ours would hit it
    n_ms = (duration_us - window_us) // 1000
    starts = rng.integers(0, n_ms, repeats) * 1000
    peer_starts = rng.integers(0, n_ms, repeats) * 1000
    ours, peer, sizes = [], [], []
    with open_recording(path) as rec, h5py.File(path, "r") as f:
        cam = rec.cameras[0]
        ms = f["ms_to_idx"][:]
        ds = [f["events"][k] for k in "xytp"]
        for a, b in zip(starts.tolist(), peer_starts.tolist()):  # the first 5 iterations are warm-up
            t0 = time.perf_counter()
            s = rec.events(cam, a, a + window_us)
            t1 = time.perf_counter()
            i0, i1 = int(ms[b // 1000]), int(ms[(b + window_us) // 1000])
            raw = [d[i0:i1] for d in ds]
            t2 = time.perf_counter()
            ours.append(t1 - t0)
            peer.append(t2 - t1)
            sizes.append(len(s))
            assert raw[0].size > 0 and len(s) > 0
    ours_ms, peer_ms = np.array(ours[5:]) * 1e3, np.array(peer[5:]) * 1e3
    print(f"{window_us / 1000:.0f} ms window ({int(np.median(sizes))} events median), {len(ours_ms)} random windows:")
    print(f"  hybridstereo.io : median {np.median(ours_ms):.2f} ms, p90 {np.percentile(ours_ms, 90):.2f} ms"
          f"  [bar < 50 ms: {'PASS' if np.median(ours_ms) < 50 else 'FAIL'}]")
    print(f"  raw h5py peer   : median {np.median(peer_ms):.2f} ms, p90 {np.percentile(peer_ms, 90):.2f} ms"
          f"  (ratio ours/peer {np.median(ours_ms) / np.median(peer_ms):.2f})")


def rss_child(path: str, window_us: int) -> None:
    from hybridstereo.io import open as open_recording

    base = vm_hwm_mb()
    n = 0
    t0 = time.perf_counter()
    with open_recording(path) as rec:
        cam = rec.cameras[0]
        for s in rec.iter_windows(cam, window_us):
            n += len(s)
    dt = time.perf_counter() - t0
    print(f"{n} {dt:.3f} {base:.1f} {vm_hwm_mb():.1f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--events", type=lambda v: int(v.replace("_", "")), default=100_000_000)
    ap.add_argument("--rate", type=float, default=2.0, help="event rate in Mev/s (sets the duration)")
    ap.add_argument("--compression", default="blosc", choices=("blosc", "zstd", "gzip", "lzf", "none"))
    ap.add_argument("--window-ms", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=105)
    ap.add_argument("--dir", type=Path, default=None, help="build the file here instead of a temp folder")
    ap.add_argument("--rss-child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    if args.rss_child:
        rss_child(args.rss_child, args.window_ms * 1000)
        return 0
    compression = None if args.compression == "none" else args.compression
    with tempfile.TemporaryDirectory(dir=args.dir, prefix="io_h5_bench_") as tmp:
        path = Path(tmp) / "events.h5"
        duration_us = build(path, args.events, args.rate, compression)
        time_windows(path, duration_us, args.window_ms * 1000, args.repeats)
        out = subprocess.run([sys.executable, __file__, "--rss-child", str(path), "--window-ms", str(args.window_ms)],
                             check=True, capture_output=True, text=True).stdout.split()
        n, dt, base, peak = int(out[0]), float(out[1]), float(out[2]), float(out[3])
        print(f"full read in {args.window_ms} ms windows: {n} events in {dt:.1f} s ({n / dt / 1e6:.1f} Mev/s); "
              f"peak RSS {peak:.0f} MB (after imports {base:.0f} MB)  [bar < 1024 MB: "
              f"{'PASS' if peak < 1024 else 'FAIL'}]")
        assert n == args.events, (n, args.events)
    print("temporary file deleted")
    return 0


if __name__ == "__main__":
    sys.exit(main())
