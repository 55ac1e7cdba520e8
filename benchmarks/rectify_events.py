"""Event rectification throughput (Mev/s): our forward-table kernel beside peers, in one process.

Peers: the plain NumPy version of the same table lookup (the tests' reference), and
dv-processing's ``StereoGeometry.remapEvents`` on the same calibration (on a subset,
since filling a dv ``EventStore`` from NumPy goes event by event).

Run (single thread, as the bars are stated per core)::

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/rectify_events.py [--events 5000000] [--repeats 7]

Prints the median of ``--repeats`` timed runs after one warm-up, and each ratio.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import cv2
import numpy as np

from hybridstereo import cpu_info
from hybridstereo import EventStream
from hybridstereo.geometry import EventRectifier, StereoCalibration, remap_events_reference


def calibration() -> StereoCalibration:
    K_l = np.array([[330.0, 0.0, 170.0], [0.0, 331.0, 128.0], [0.0, 0.0, 1.0]])
    K_r = np.array([[327.0, 0.0, 175.0], [0.0, 328.5, 133.0], [0.0, 0.0, 1.0]])
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    return StereoCalibration(K_left=K_l, dist_left=[-0.30, 0.10, 0.001, -0.002, 0.0], K_right=K_r,
                             dist_right=[-0.28, 0.09, 0.0, 0.001, 0.0], R=R, T=[-0.06, 0.001, 0.002],
                             width=346, height=260)


def median_s(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=int, default=5_000_000)
    ap.add_argument("--dv-events", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only

    rng = np.random.default_rng(0)
    n = args.events
    stream = EventStream.from_arrays(x=rng.integers(0, 346, n), y=rng.integers(0, 260, n),
                                     t=np.sort(rng.integers(0, 10**7, n)), p=rng.integers(0, 2, n),
                                     width=346, height=260)
    calib = calibration()
    t0 = time.perf_counter()
    rect = EventRectifier(calib, "left")
    build_s = time.perf_counter() - t0

    print(f"# {platform.processor() or platform.machine()}, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}, "
          f"{n} events at 346x260, median of {args.repeats}")
    print(f"table build (undistortPoints on {346 * 260} pixels): {build_s * 1e3:.1f} ms")
    ours = median_s(lambda: rect.rectify(stream), args.repeats)
    ref = median_s(lambda: remap_events_reference(stream.events, rect.table, 346), args.repeats)
    copy = median_s(lambda: stream.events.copy(), args.repeats)
    rows = [("hybridstereo EventRectifier (Numba)", ours, n), ("NumPy table lookup (reference)", ref, n),
            ("NumPy copy of the same events (memory-bound floor)", copy, n)]

    try:
        import dv_processing as dv
    except ImportError:
        dv = None
    if dv is not None:
        m = min(args.dv_events, n)
        store = dv.EventStore()
        ev = stream.events[:m]
        for t, x, y, p in zip(ev["t"].tolist(), ev["x"].tolist(), ev["y"].tolist(), ev["p"].tolist()):
            store.push_back(t, x, y, bool(p))
        M = np.eye(4, dtype=np.float32)  # dv's transformationToC0: from camera zero to this camera
        M[:3, :3], M[:3, 3] = calib.R, calib.T
        cams = []
        for i, (K, d, tr) in enumerate(((calib.K_left, calib.dist_left, np.eye(4, dtype=np.float32)),
                                        (calib.K_right, calib.dist_right, M))):
            cams.append(dv.camera.calibrations.CameraCalibration(
                f"cam{i}", ("left", "right")[i], i == 0, (346, 260), (float(K[0, 2]), float(K[1, 2])),
                (float(K[0, 0]), float(K[1, 1])), [float(v) for v in d],
                dv.camera.DistortionModel.RADIAL_TANGENTIAL, dv.kinematics.Transformationf(0, tr), None))
        geo = dv.camera.StereoGeometry(cams[0], cams[1])
        pos = geo.CameraPosition.LEFT
        dv_s = median_s(lambda: geo.remapEvents(pos, store), max(1, args.repeats // 2))
        rows.append((f"dv-processing StereoGeometry.remapEvents ({m} events)", dv_s, m))

    base = n / ours / 1e6
    for name, sec, count in rows:
        mevs = count / sec / 1e6
        print(f"{name:55s} {mevs:9.1f} Mev/s   ours / this = {base / mevs:6.1f}x")


if __name__ == "__main__":
    main()
