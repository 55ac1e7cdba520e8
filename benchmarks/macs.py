"""Multiply-accumulates per disparity map of each network, and the fraction of the CPU's peak they reach.

Run (quiet machine for the timing; the MAC counts do not depend on the machine):

    .venv/bin/python benchmarks/macs.py --threads 2 --size 346x260 [--no-timing]

MACs are counted by ``torch.utils.flop_counter.FlopCounterMode`` over one fp32 forward pass of the
unfused network at the padded size (convolutions, transposed convolutions and matrix products;
element-wise work, grid sampling and soft-argmin are not counted) and halved (PyTorch counts 2 FLOPs per MAC). The peak is
the FMA peak of the cores used: ``threads × GHz × (FMA units × vector lanes × 2)``, with the lanes from
the CPU's widest vector extension (AVX-512: 16 fp32, AVX2: 8) and 2 FMA units per core (Zen 2/3/4,
Skylake-SP and later Xeons); the clock is read from ``/proc/cpuinfo`` (the current, not the boost
clock), so the fraction is an estimate. Timing runs the network as ``predict`` does
(``prepare_for_inference``); random weights (the work does not depend on them).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch.utils.flop_counter import FlopCounterMode

from hybridstereo import cpu_info
from hybridstereo.learned import (ActiveEventNet, ActiveEventNetPlus, ActiveEventNetPlusSeeded,
                                  prepare_for_inference)


def _inputs(net, height, width):
    h, w = 16 * -(-height // 16), 16 * -(-width // 16)
    bins = getattr(net.settings, "num_bins", 1)
    shape = (1, 3, h, w) if isinstance(net, ActiveEventNet) else (1, bins, 3, h, w)
    left, right = torch.rand(shape), torch.rand(shape)
    extra = {}
    if isinstance(net, ActiveEventNetPlusSeeded):
        seed = torch.full((1, h, w), float("nan"))
        seed[:, ::3, ::3] = 20.0
        extra = {"seed": seed}
    return (left, right), extra


def count_macs(net, height, width) -> float:
    """MACs of one forward pass (see the module docstring)."""
    args, extra = _inputs(net, height, width)
    # with autograd on: under no_grad / inference_mode the cost volume runs fused oneDNN convolutions
    # (conv2d_activation) that the counter does not see, and the count came out at half the real one
    with FlopCounterMode(display=False) as counter:
        net(*args, **extra)
    return counter.get_total_flops() / 2


def median_ms(net, height, width, repeats: int) -> float:
    args, extra = _inputs(net, height, width)
    times = []
    with torch.inference_mode():
        net(*args, **extra)
        for _ in range(repeats):
            t0 = time.perf_counter()
            net(*args, **extra)
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def peak_gflops(threads: int) -> float | None:
    """fp32 FMA peak of ``threads`` cores in GFLOP/s (None when the clock is unknown)."""
    mhz = None
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("cpu MHz"):
                mhz = float(line.split(":")[1])
                break
    except OSError:
        return None
    if mhz is None:
        return None
    lanes = 16 if cpu_info().has_avx512 else 8
    return threads * mhz / 1e3 * 2 * lanes * 2


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="346x260", help="WIDTHxHEIGHT")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-timing", action="store_true", help="MAC counts only")
    args = ap.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    torch.set_num_threads(args.threads)
    print(f"CPU: {cpu_info().describe()}; torch {torch.__version__}, {args.threads} thread(s), fp32, {width}x{height}")
    nets = {"activeeventnet": ActiveEventNet(max_disp=96), "activeeventnet (max_disp 192)": ActiveEventNet(),
            "activeeventnet_plus (T=3)": ActiveEventNetPlus(max_disp=96, num_bins=3, temporal_residual=True),
            "activeeventnet_plus_seeded (T=3)": ActiveEventNetPlusSeeded(max_disp=96, num_bins=3)}
    peak = peak_gflops(args.threads)
    print("| network | parameters | GMAC per map | median ms | GFLOP/s | fraction of peak |")
    print("|---|---|---|---|---|---|")
    for name, net in nets.items():
        net = net.eval()
        macs = count_macs(net, height, width)  # before the fused oneDNN ops, which the counter does not see
        params = sum(p.numel() for p in net.parameters())
        net = prepare_for_inference(net)
        if args.no_timing:
            print(f"| {name} | {params / 1e6:.3f} M | {macs / 1e9:.2f} | – | – | – |")
            continue
        ms = median_ms(net, height, width, args.repeats)
        gflops = 2 * macs / ms / 1e6
        frac = f"{gflops / peak:.1%}" if peak else "–"
        print(f"| {name} | {params / 1e6:.3f} M | {macs / 1e9:.2f} | {ms:.0f} | {gflops:.1f} | {frac} |")
    if peak:
        print(f"peak estimate: {peak:.0f} GFLOP/s ({args.threads} cores × FMA × {'AVX-512' if cpu_info().has_avx512 else 'AVX2'})")


if __name__ == "__main__":
    main()
