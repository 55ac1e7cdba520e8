"""Latency of ActiveEventNet / ActiveEventNet+ on CPU: loop reference vs batched vs bf16 vs ONNX Runtime.

Run (quiet machine, 2 cores as in the issue):

    .venv/bin/python benchmarks/learned.py --threads 2 --sizes 352x272 640x480

Prints median milliseconds after warm-up and the ratio to the fp32 loop reference of the same run
(the whole-network rows timed in interleaved rounds),
for the cost-volume stage alone and for the whole network, plus the per-bin latency of streaming
ActiveEventNet+ against ActiveEventNet. The whole-network reference is the reference code's computation:
the per-disparity cost-volume loop and the two-step head (192-plane volume, softmax); every other row,
one "loop, fused head" row included, takes the fused CPU head. Weights are random (latency does not
depend on them).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import tempfile
import time
from pathlib import Path

import torch

from hybridstereo import cpu_info
from hybridstereo.learned import (ActiveEventNet, ActiveEventNetPlus, CostVolume, StreamingActiveEventNetPlus,
                                  export_onnx, fold_batchnorm, fuse_activations, prepare_for_inference,
                                  to_channels_last)


def interleaved_medians_ms(fns, *, repeats: int, warmup: int = 1) -> list[float]:
    """Median ms of each function, timed in ``repeats`` rounds that call every function once in turn,
    so a slow spell of a shared machine hits every row alike (block timing made ratios drift by ±20 %)."""
    for fn in fns:
        for _ in range(warmup):
            fn()
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, times):
            t0 = time.perf_counter()
            fn()
            out.append((time.perf_counter() - t0) * 1e3)
    return [statistics.median(t) for t in times]


def median_ms(fn, *, repeats: int, warmup: int = 1) -> float:
    """Median ms of ``fn`` over ``repeats`` back-to-back calls after ``warmup`` calls."""
    return interleaved_medians_ms([fn], repeats=repeats, warmup=warmup)[0]


def bf16(fn):
    def run():
        with torch.autocast("cpu", dtype=torch.bfloat16):
            return fn()
    return run


def report(title, rows, reference):
    print(f"\n{title}")
    for name, ms in rows:
        print(f"  {name:<44s} {ms:9.1f} ms   {rows[0][1] / ms if reference else 1.0:5.2f}x vs {rows[0][0]}")


def bench_cost_volume(height, width, max_disp, repeats):
    h, w = height // 4, width // 4
    gen = torch.Generator().manual_seed(0)
    left, right = torch.randn(1, 32, h, w, generator=gen), torch.randn(1, 32, h, w, generator=gen)
    batched = CostVolume(max_disp // 4).eval()
    loop = CostVolume(max_disp // 4, reference_loop=True).eval()
    loop.load_state_dict(batched.state_dict())
    cl = [t.contiguous(memory_format=torch.channels_last) for t in (left, right)]
    rows = [("loop fp32 (reference)", median_ms(lambda: loop(left, right), repeats=repeats)),
            ("batched fp32", median_ms(lambda: batched(left, right), repeats=repeats))]
    if cpu_info().bf16_convolutions:
        rows += [("batched bf16 autocast", median_ms(bf16(lambda: batched(left, right)), repeats=repeats)),
                 ("batched bf16 autocast, channels-last", median_ms(bf16(lambda: batched(*cl)), repeats=repeats))]
    report(f"cost volume stage alone, {width}x{height} input (features {w}x{h}, D'={max_disp // 4})", rows, True)


def bench_network(height, width, max_disp, repeats, threads, onnx):
    gen = torch.Generator().manual_seed(0)
    left, right = torch.randn(1, 3, height, width, generator=gen), torch.randn(1, 3, height, width, generator=gen)
    net = ActiveEventNet(max_disp=max_disp).eval()
    loop = ActiveEventNet(max_disp=max_disp, reference_loop=True).eval()
    loop.load_state_dict(net.state_dict())
    reference = copy.deepcopy(loop)
    reference.heads.fused_inference = False  # the reference code's head: 192-plane volume, softmax
    net_cl = ActiveEventNet(max_disp=max_disp).eval()
    net_cl.load_state_dict(net.state_dict())
    net_cl = to_channels_last(net_cl)
    folded = fold_batchnorm(copy.deepcopy(net))
    fused_contiguous = fuse_activations(fold_batchnorm(copy.deepcopy(net)))
    fast = prepare_for_inference(copy.deepcopy(net))  # what predict runs (channels-last, any precision)
    cl = [t.contiguous(memory_format=torch.channels_last) for t in (left, right)]
    variants = [("eager loop fp32 (reference)", lambda: reference(left, right)),
                ("eager loop fp32, fused head", lambda: loop(left, right)),
                ("eager batched fp32", lambda: net(left, right)),
                ("eager batched fp32, BatchNorm folded", lambda: folded(left, right)),
                ("fp32, BN+act fused, contiguous", lambda: fused_contiguous(left, right)),
                ("fp32, BN+act fused, channels-last (predict)", lambda: fast(left, right))]
    if cpu_info().bf16_convolutions:
        variants += [("eager batched bf16 autocast", bf16(lambda: net(left, right))),
                     ("eager batched bf16, channels-last", bf16(lambda: net_cl(*cl))),
                     ("bf16, channels-last, BN+act fused (predict)", bf16(lambda: fast(*cl)))]
    rows = list(zip([name for name, _ in variants],
                    interleaved_medians_ms([fn for _, fn in variants], repeats=repeats)))
    if onnx:
        import onnxruntime as ort

        with tempfile.TemporaryDirectory() as tmp:
            path = export_onnx(net, Path(tmp) / "aen.onnx", height=height, width=width)
            options = ort.SessionOptions()
            options.intra_op_num_threads = threads
            session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            feeds = {"left": left.numpy(), "right": right.numpy()}
            rows.append(("ONNX Runtime fp32", median_ms(lambda: session.run(None, feeds), repeats=repeats)))
    report(f"ActiveEventNet, whole network, {width}x{height}, max_disp {max_disp}", rows, True)


def bench_streaming(height, width, max_disp, repeats):
    gen = torch.Generator().manual_seed(0)
    net = ActiveEventNet(max_disp=max_disp).eval()
    plus = ActiveEventNetPlus(max_disp=max_disp).eval()
    left, right = torch.randn(1, 3, height, width, generator=gen), torch.randn(1, 3, height, width, generator=gen)
    windowed_l = left[:, None].repeat(1, 3, 1, 1, 1)
    stream = StreamingActiveEventNetPlus(plus)
    for _ in range(3):
        stream.push(left, right)
    rows = [("ActiveEventNet (one pair)", median_ms(lambda: net(left, right), repeats=repeats)),
            ("ActiveEventNet+ streaming, per new bin", median_ms(lambda: stream.push(left, right), repeats=repeats)),
            ("ActiveEventNet+ windowed (T=3 front ends)", median_ms(lambda: plus(windowed_l, windowed_l),
                                                                   repeats=repeats))]
    print(f"\nstreaming vs single-frame, {width}x{height}, fp32 batched (ratio = ActiveEventNet / row)")
    for name, ms in rows:
        print(f"  {name:<38s} {ms:9.1f} ms   latency {ms / rows[0][1]:5.2f}x ActiveEventNet")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--sizes", nargs="+", default=["352x272"], help="WIDTHxHEIGHT, multiples of 16")
    parser.add_argument("--max-disp", type=int, default=192)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-onnx", action="store_true")
    parser.add_argument("--skip", nargs="*", default=[], choices=["cost", "network", "streaming"])
    args = parser.parse_args(argv)
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only
    torch.set_num_threads(args.threads)
    bf16_note = "bf16 rows" if cpu_info().bf16_convolutions else f"no bf16 rows ({cpu_info().missing_bf16_features()})"
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {bf16_note}; "
          f"medians of {args.repeats} after 1 warm-up")
    with torch.inference_mode():
        for size in args.sizes:
            width, height = (int(v) for v in size.lower().split("x"))
            if "cost" not in args.skip:
                bench_cost_volume(height, width, args.max_disp, args.repeats)
            if "network" not in args.skip:
                bench_network(height, width, args.max_disp, args.repeats, args.threads, not args.no_onnx)
            if "streaming" not in args.skip:
                bench_streaming(height, width, args.max_disp, args.repeats)


if __name__ == "__main__":
    main()
