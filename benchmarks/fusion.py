"""Runtime of events + frames fusion against the events-only ActiveEventNet+ (same windowing), CPU.

Both models are run in the same process on the same random inputs (T event bins plus one frame
pair), eval mode, fp32 and bf16 (autocast + channels-last); prints medians and the ratio
fused / events-only (issue bar: ≤ 1.3×) and the frame-missing path (should be 1.0×).

    .venv/bin/python benchmarks/fusion.py --threads 2 --size 352x272
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from hybridstereo import cpu_info


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--size", default="352x272", help="WIDTHxHEIGHT, multiples of 16")
    ap.add_argument("--max-disp", type=int, default=192)
    ap.add_argument("--bins", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"# CPU: {cpu_info().describe()}", flush=True)  # figures hold for this CPU only

    from hybridstereo.learned import ActiveEventNetPlus, ActiveEventNetPlusFusion, to_channels_last

    torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.split("x"))
    torch.manual_seed(0)
    fused = ActiveEventNetPlusFusion(max_disp=args.max_disp, num_bins=args.bins).eval()
    events_only = ActiveEventNetPlus(max_disp=args.max_disp, num_bins=args.bins).eval()
    events_only.load_state_dict(fused.state_dict(), strict=False)
    left, right = torch.randn(2, 1, args.bins, 3, h, w)
    fl, fr = torch.randn(2, 1, 1, h, w)
    age = [30_000]
    print(f"torch {torch.__version__}, {args.threads} threads, {w}x{h}, T = {args.bins}, max_disp {args.max_disp}; "
          f"medians of {args.repeats} after 1 warm-up")
    for precision in ("fp32", "bf16") if cpu_info().bf16_convolutions else ("fp32",):
        cl = precision == "bf16"
        models = [to_channels_last(m) if cl else m for m in (fused, events_only)]
        ctx = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if cl else torch.no_grad

        def run(model, **frames):
            with torch.no_grad(), ctx():
                return model(left, right, **frames)

        base = median_ms(lambda: run(models[1]), args.repeats)
        both = median_ms(lambda: run(models[0], frames_left=fl, frames_right=fr, frame_age_us=age), args.repeats)
        missing = median_ms(lambda: run(models[0]), args.repeats)
        print(f"  {precision}: events-only ActiveEventNet+ {base:8.1f} ms | events+frames {both:8.1f} ms "
              f"({both / base:.2f}x) | frame missing {missing:8.1f} ms ({missing / base:.2f}x)")


if __name__ == "__main__":
    main()
