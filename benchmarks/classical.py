"""Classical track benchmark: OpenCV SGBM/3WAY/HH vs the Numba census matcher, speed and accuracy.

Prints, all in one process so the ratios compare like with like:

1. ms per pair at 346x260 for D = 64/96/192 on 1 and 2 threads (``cv2.setNumThreads`` and
   ``numba.set_num_threads``): in rounds that run each method 4 times in a row, the median (and
   best) of the back-to-back ("warm") calls and the median of each round's first ("cold") call,
   right after the other matchers ran; the ratios of the census matcher (3 paths, the path set of
   SGBM_3WAY, and the 4-path default) to OpenCV SGBM_3WAY of the same D and thread count. The
   OpenMP wait policy matters for the census matcher (its threads sleep between calls under
   ``OMP_WAIT_POLICY=PASSIVE``, the ``scripts/env.sh`` default): it is printed;
2. EPE, D1-all and density (``hybridstereo.metrics.evaluate``, max_disp 192) on simulated
   active-stereo bins with ground truth (count images of the label windows), for OpenCV's three
   modes and the census matcher with 3 and 4 paths, with its default checks and with the looser
   ones (:data:`LOOSE`) that answer about as many pixels as SGBM_3WAY; with ``--split DIR`` also
   on every label of a simulated dataset's test split (``hybridstereo simulate-dataset``);
3. pattern-aware matching (lock-in pattern images, ``pattern_sgm``) against the same census
   matcher on the plain event image on the ``high-speed``, low-light and ``texture-less`` scenes;
4. the density answered on a static scene with the projector off (should be ~0).

Run from the repository root on a quiet machine::

    .venv/bin/python benchmarks/classical.py                    # everything (simulation: minutes)
    .venv/bin/python benchmarks/classical.py --only speed --repeats 50
    .venv/bin/python benchmarks/classical.py --data synthetic   # no simulator: blinking-dot pairs
    .venv/bin/python benchmarks/classical.py --only accuracy --split data/sim_v2 --max-labels 10

The timing input is a real active-stereo bin pair (content barely changes SGM run time).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from hybridstereo import cpu_info

WINDOW_US = 50_000
LOOSE = dict(uniqueness=0.05, lr_max_diff=2, P2=120)  # census checks that answer about as often as SGBM_3WAY


def simulate(preset: str, *, duration_s: float, seed: int, **kwargs):
    from hybridstereo.sim import SimulationSettings, simulate_sequence

    r = simulate_sequence(SimulationSettings.from_preset(preset, duration_s=duration_s, seed=seed, **kwargs))
    return r.left, r.right, np.asarray(r.label_times_us), np.asarray(r.disparity, dtype=np.float32)


def synthetic(seed: int, *, noise_hz: float = 0.0):
    from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

    duration = 600_000
    truth = slanted_plane_disparity(d0=20.0, dx=0.05, dy=0.03)
    left, right, _ = blinking_dot_pair(truth, duration_us=duration, noise_hz=noise_hz, rng=seed)
    times = np.arange(WINDOW_US * 10, duration + 1, WINDOW_US, dtype=np.int64)
    return left, right, times, np.broadcast_to(truth, (times.size,) + truth.shape).copy()


def count_bins(stream, times_us):
    from hybridstereo import representations as rep

    img = rep.to_single_channel(rep.count_image(stream, times_us=times_us, window_us=WINDOW_US), mode="sum")
    return rep.normalize_to_uint8(img)


def timed_rounds(fns: dict, rounds: int, block: int = 4) -> dict:
    """``{name: (warm median ms, warm best ms, cold median ms)}`` from ``rounds`` rounds in which every
    function runs ``block`` times in a row, in turn.

    The first call of each block comes right after the other methods ran (their buffers in the
    caches, the thread pools asleep): "cold". The other calls are back to back: "warm". Rounds
    spread a slow spell of a shared machine over every method alike.
    """
    for fn in fns.values():
        fn()
        fn()
    warm = {name: [] for name in fns}
    cold = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            for i in range(block):
                t0 = time.perf_counter()
                fn()
                (cold if i == 0 else warm)[name].append(time.perf_counter() - t0)
    return {name: (statistics.median(warm[name]) * 1e3, min(warm[name]) * 1e3, statistics.median(cold[name]) * 1e3)
            for name in fns}


def opencv_matchers(max_disp: int):
    from hybridstereo.classical import SGBMSettings

    return {name: SGBMSettings(max_disp=max_disp, mode=mode, block_size=5).create()
            for name, mode in (("SGBM", "sgbm"), ("3WAY", "3way"), ("HH", "hh"))}


def census_settings(max_disp: int, paths: int = 4, **kwargs):
    from hybridstereo.classical import CensusSettings

    return CensusSettings(max_disp=max_disp, paths=paths, **kwargs)


def speed(left8: np.ndarray, right8: np.ndarray, repeats: int) -> None:
    import os

    import cv2
    import numba

    from hybridstereo.classical import CensusMatcher

    print(f"\n== speed: ms per pair, {left8.shape[1]}x{left8.shape[0]}, warm median (best) over {repeats} rounds "
          "of 3 back-to-back calls, and the cold first call of each round; census3 = 3 paths, census4 = 4 paths "
          f"(default); OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')}")
    names = ("SGBM", "3WAY", "HH", "census3", "census4")
    print(f"{'D':>4} {'thr':>3} | " + " ".join(f"{n:>15}" for n in names)
          + " | c3/3WAY c4/3WAY | cold: 3WAY census3 ratio")
    for max_disp in (64, 96, 192):
        census = {f"census{p}": CensusMatcher(census_settings(max_disp, paths=p)) for p in (3, 4)}
        cv = opencv_matchers(max_disp)
        for threads in (1, 2):
            cv2.setNumThreads(threads)
            numba.set_num_threads(threads)
            fns = {name: (lambda m=m: m.compute(left8, right8)) for name, m in {**cv, **census}.items()}
            res = timed_rounds(fns, repeats)
            cols = " ".join(f"{res[k][0]:7.2f} ({res[k][1]:5.2f})" for k in names)
            ratios = f"{res['census3'][0] / res['3WAY'][0]:7.2f} {res['census4'][0] / res['3WAY'][0]:7.2f}"
            cold = f"{res['3WAY'][2]:10.2f} {res['census3'][2]:7.2f} {res['census3'][2] / res['3WAY'][2]:5.2f}"
            print(f"{max_disp:4d} {threads:3d} | {cols} | {ratios} | {cold}")
    print(f"Numba threading layer: {numba.threading_layer()}")


def score(pred, gt) -> str:
    from hybridstereo.metrics import evaluate

    r = evaluate(pred, gt, max_disp=192)
    return f"EPE {r['epe']:6.3f}  D1 {r['d1']:6.3f}  density {r['density']:5.3f}"


def accuracy(left, right, times, gt, label: str) -> None:
    from hybridstereo.classical import census_sgm, from_opencv_disparity

    l8, r8 = count_bins(left, times), count_bins(right, times)
    print(f"\n== accuracy on {label}: {times.size} bins of {WINDOW_US} µs (count image), D = 64")
    for name, m in opencv_matchers(64).items():
        pred = np.stack([from_opencv_disparity(m.compute(a, b), 64) for a, b in zip(l8[:, 0], r8[:, 0])])
        print(f"  OpenCV {name:15s} {score(pred, gt)}")
    for paths in (3, 4):
        for checks, kwargs in (("", {}), (", loose", LOOSE)):
            pred = census_sgm(l8, r8, max_disp=64, paths=paths, **kwargs)
            print(f"  census {paths} paths{checks:7s} {score(pred, gt)}")


def split_accuracy(data_dir: str, max_labels: int | None) -> None:
    """The accuracy rows over the labels of a dataset's test split (frame-averaged, and per sequence)."""
    from hybridstereo import sgm
    from hybridstereo.classical import census_sgm
    from hybridstereo.evaluation import EvalSettings, StreamMethod, average_frames, evaluate_sequence, find_sequences

    def census(paths, kwargs):
        return lambda l, r, t, w, meta: census_sgm(l, r, times_us=t, window_us=w, max_disp=64, paths=paths, **kwargs)

    methods = {"OpenCV 3WAY": lambda l, r, t, w, meta: sgm(l, r, times_us=t, window_us=w, max_disp=64, mode="3way")}
    for paths in (3, 4):
        for checks, kwargs in (("", {}), (", loose", LOOSE)):
            methods[f"census {paths} paths{checks}"] = census(paths, kwargs)
    settings = EvalSettings(max_labels=max_labels)
    frames = {name: [] for name in methods}
    print(f"\n== accuracy on the test split of {data_dir} (count images of the label period, D = 64)")
    for seq, _, opener in find_sequences(data_dir, split="test"):
        recording = opener()
        for name, fn in methods.items():
            result = evaluate_sequence(recording, StreamMethod(name, fn), settings)
            frames[name] += result["frames"]
            s = result["summary"]
            print(f"  {seq[:40]:40s} {name:21s} EPE {s['epe']:6.3f}  D1 {s['d1']:6.3f}  density {s['density']:5.3f}")
    for name, fr in frames.items():
        s = average_frames(fr)
        print(f"  {'all ' + str(len(fr)) + ' bins':40s} {name:21s} EPE {s['epe']:6.3f}  D1 {s['d1']:6.3f}  "
              f"density {s['density']:5.3f}")


def pattern_vs_plain(left, right, times, gt, label: str) -> None:
    from hybridstereo.classical import census_sgm, pattern_sgm

    plain = census_sgm(count_bins(left, times), count_bins(right, times), max_disp=64)
    aware = pattern_sgm(left, right, times, WINDOW_US, max_disp=64)
    print(f"  {label:24s} plain event image: {score(plain, gt)}")
    print(f"  {'':24s} pattern-aware:     {score(aware, gt)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--duration-s", type=float, default=0.3, help="simulated seconds per scene")
    ap.add_argument("--data", choices=("sim", "synthetic"), default="sim")
    ap.add_argument("--only", choices=("speed", "accuracy", "pattern", "static"), action="append")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--split", metavar="DIR", help="also score the accuracy rows on DIR's test split")
    ap.add_argument("--max-labels", type=int, help="labels per test-split sequence (default: all)")
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    parts = args.only or ["speed", "accuracy", "pattern", "static"]

    def scene(preset, **kw):
        if args.data == "sim":
            return simulate(preset, duration_s=args.duration_s, seed=args.seed, **kw)
        return synthetic(args.seed, noise_hz=kw.get("noise_hz", 0.0))

    t0 = time.perf_counter()
    indoor = scene("indoor")
    print(f"data: {args.data}; indoor scene ready in {time.perf_counter() - t0:.1f} s "
          f"({len(indoor[0])} + {len(indoor[1])} events, {indoor[2].size} labels)")
    if "speed" in parts:
        k = indoor[2].size - 1
        l8, r8 = count_bins(indoor[0], indoor[2][k:]), count_bins(indoor[1], indoor[2][k:])
        speed(l8[0, 0], r8[0, 0], args.repeats)
    if "accuracy" in parts:
        accuracy(*indoor, label=f"{args.data} indoor, projector on")
        if args.split:
            split_accuracy(args.split, args.max_labels)
    if "pattern" in parts:
        print("\n== pattern-aware vs plain event image (census SGM, D = 64)")
        if args.data == "sim":
            cases = (("high-speed", {}), ("indoor low light", dict(light="low")), ("texture-less", {}))
            for label, kw in cases:
                preset = label.split()[0]
                pattern_vs_plain(*scene(preset, **kw), label=label)
        else:
            pattern_vs_plain(*synthetic(args.seed, noise_hz=200.0), label="synthetic + 200 Hz noise")
    if "static" in parts and args.data == "sim":
        from hybridstereo.classical import census_sgm, pattern_sgm

        left, right, times, gt = scene("static", projector=False, motion="static")
        plain = census_sgm(count_bins(left, times), count_bins(right, times), max_disp=64)
        aware = pattern_sgm(left, right, times, WINDOW_US, max_disp=64, f_mod=60.0)
        print(f"\n== static scene, projector off ({len(left)} left events): answered fraction of pixels "
              f"plain {np.isfinite(plain).mean():.4f}, pattern-aware {np.isfinite(aware).mean():.4f}")


if __name__ == "__main__":
    main()
