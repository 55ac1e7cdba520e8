"""Where the seeded network errs: dense EPE split by each pixel's distance to the nearest census_pattern seed.

Run (a simulated test split, e.g. ``simulate-dataset --out data/sim_v2 --train 24 --val 2 --test 3
--duration 1.5 --splits test``):

    .venv/bin/python benchmarks/seeded_by_seed_distance.py data/sim_v2/test/indoor_slow_* \\
        data/sim_v2/test/indoor_static_* [--weights FILE] [--labels 8] [--peers activeeventnet activeeventnet_plus]

For each sequence, its last ``--labels`` labels: census_pattern at the known modulation frequency
(``classical_hints``, as ``predict`` computes its seed), the seeded network on that seed, and per band
of distance to the nearest seed pixel (px): the share of the valid ground-truth pixels, their EPE, the
share above 1 px, and the band's share of the summed error; then the signed error's median and mean.
It tells whether the dense error is the seed's own (distance 0) or the completion far from it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage

from hybridstereo import cpu_info
from hybridstereo.io.dataset import open_sequence
from hybridstereo.learned import classical_hints, load_network, predict, prepare_for_inference

#: census_pattern demodulates over the last 0.5 s (``classical.pattern_sgm``).
_PATTERN_HISTORY_US = 500_000
#: Distance bands (px): on a seed, next to one, and ever farther.
BANDS = (0.0, 0.5, 2.5, 5.5, 10.5, 20.5, np.inf)


def parse_network_arguments(parser: argparse.ArgumentParser, argv=None) -> argparse.Namespace:
    """Add the arguments both seeded benchmarks share (sequences, weights, labels, peers, threads) and parse."""
    parser.add_argument("sequences", nargs="+", help="simulated sequence folders (with ground-truth disparity)")
    parser.add_argument("--weights", default=None, help="seeded network weights (default: shipped)")
    parser.add_argument("--labels", type=int, default=8, help="the last N labels of each sequence")
    parser.add_argument("--peers", nargs="*", default=[], help="plain networks scored on the same pixels "
                        "(e.g. activeeventnet activeeventnet_plus; shipped weights)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"# CPU: {cpu_info().describe()}")
    return args


def networks(args: argparse.Namespace):
    """(the seeded network, {name: plain network}) ready for inference."""
    net = prepare_for_inference(load_network("activeeventnet_plus_seeded", args.weights))
    return net, {name: prepare_for_inference(load_network(name)) for name in args.peers}


@dataclass
class LabelAnswers:
    """One label: its time (µs), ground truth, census_pattern seed ``[H, W]`` (px, NaN = none), the left events
    of its window and census_pattern's history, and the answers (seeded network first, then each peer)."""

    t_us: int
    gt: np.ndarray
    seed: np.ndarray
    left: object
    answers: list


def label_window_us(seq) -> int:
    """A sequence's bin length (µs): its median label spacing."""
    return int(np.median(np.diff(seq.label_times_us)))


def answers_at(seq, i: int, net, peers: dict, *, window: int, f_mod: float) -> LabelAnswers:
    """Label ``i`` of ``seq`` with bins of ``window`` µs: census_pattern at ``f_mod`` (as ``predict`` seeds itself),
    the seeded network on that seed, and each peer on the same events."""
    t = int(seq.label_times_us[i])
    start = t - max(3 * window, _PATTERN_HISTORY_US)  # the three bins, census_pattern's history
    left, right = seq.events("left", start, t), seq.events("right", start, t)
    seed, conf = classical_hints(left, right, t, window, method="census_pattern", max_disp=96, f_mod=f_mod)
    answers = [predict(left, right, model=net, times_us=[t], window_us=window, hints=seed[None],
                       hint_confidence=conf[None])[0]]
    answers += [predict(left, right, model=peer, times_us=[t], window_us=window)[0] for peer in peers.values()]
    return LabelAnswers(t, seq.disparity(i), seed, left, answers)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--f-mod", type=float, default=60.0, help="projector modulation (Hz)")
    args = parse_network_arguments(parser, argv)
    net, peers = networks(args)
    for folder in args.sequences:
        seq = open_sequence(folder)
        window = label_window_us(seq)
        errors = [[] for _ in BANDS[:-1]]
        peer_errors = {name: [[] for _ in BANDS[:-1]] for name in peers}
        signed = []
        for i in range(max(0, len(seq) - args.labels), len(seq)):
            label = answers_at(seq, i, net, peers, window=window, f_mod=args.f_mod)
            gt, seed, d = label.gt, label.seed, label.answers[0]
            distance = ndimage.distance_transform_edt(~np.isfinite(seed))
            valid = np.isfinite(gt) & (gt > 0)
            signed.append((d - gt)[valid])
            answers = [(d, errors)] + [(a, peer_errors[name]) for name, a in zip(peers, label.answers[1:])]
            for k, (lo, hi) in enumerate(zip(BANDS[:-1], BANDS[1:])):
                in_band = valid & (distance >= lo) & (distance < hi)
                for answer, table in answers:
                    table[k].append(np.abs(answer - gt)[in_band])
        errors = [np.concatenate(e) for e in errors]
        peer_errors = {name: [np.concatenate(e) for e in table] for name, table in peer_errors.items()}
        total_n, total_err = sum(e.size for e in errors), sum(e.sum() for e in errors)
        print(f"\n{folder} (last {args.labels} labels)")
        print("| distance to seed (px) | share of pixels | EPE | > 1 px | share of the error |"
              + "".join(f" {name} EPE |" for name in peers))
        print("|---|---|---|---|---|" + "---|" * len(peers))
        for k, ((lo, hi), e) in enumerate(zip(zip(BANDS[:-1], BANDS[1:]), errors)):
            band = f"[{lo:g}, {hi:g})" if np.isfinite(hi) else f">= {lo:g}"
            if e.size == 0:
                print(f"| {band} | 0 | – | – | – |" + " – |" * len(peers))
                continue
            print(f"| {band} | {e.size / total_n:.3f} | {e.mean():.3f} | {np.mean(e > 1):.3f} | {e.sum() / total_err:.3f} |"
                  + "".join(f" {table[k].mean():.3f} |" for table in peer_errors.values()))
        s = np.concatenate(signed)
        print(f"signed error: median {np.median(s):+.3f} px, mean {s.mean():+.3f} px; dense EPE {np.abs(s).mean():.3f} px")


if __name__ == "__main__":
    main()
