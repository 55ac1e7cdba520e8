"""``hybridstereo eval``: compare methods on a dataset folder, write tables and figures."""

from __future__ import annotations

from pathlib import Path

from ._args import device, int_list, key_value, name_list, positive_float, positive_int


def register(subparsers):
    from ..evaluation import CLASSICAL_MAX_DISP, METHOD_NAMES

    p = subparsers.add_parser("eval", help="run disparity methods over a dataset and write results.csv/.md")
    p.add_argument("--data", required=True, help="dataset root, split folder or one sequence folder")
    p.add_argument("--methods", type=name_list(METHOD_NAMES), default="sgbm,census_pattern",
                   help=f"comma-separated, from: {','.join(METHOD_NAMES)} (census = census SGM on count images, "
                        "census_pattern = on lock-in pattern images; sgm_recon = SGBM on reconstructions; "
                        "activeeventnet_plus_seeded = census_pattern refined and completed by the seeded network; "
                        "*_guided = the network guided by census_pattern's answers; activeeventnet_plus_fusion = "
                        "events + APS frames, see --modality/--frame-rate)")
    p.add_argument("--out", required=True, help="output folder (reruns resume from out/partial)")
    p.add_argument("--split", default="test", help="split sub-folder when the dataset has one (default: test)")
    p.add_argument("--paper-variant", choices=("real", "sim"), default=None,
                   help="the paper's .npy layout: which dataset (f·B, depth unit); default: from the depth shape")
    p.add_argument("--max-labels", type=positive_int, default=None, help="labels per sequence, evenly spaced (default: all)")
    p.add_argument("--window-us", type=positive_int, default=None, help="bin length in µs (default: the label period)")
    p.add_argument("--max-disp", type=positive_int, default=CLASSICAL_MAX_DISP,
                   help=f"search range of the classical matchers in px (default {CLASSICAL_MAX_DISP})")
    p.add_argument("--weights", type=key_value, action="append", default=[], metavar="MODEL=PATH",
                   help="weights file for a learned method (default: the shipped weights)")
    p.add_argument("--modality", choices=("events", "frames", "events+frames"), default=None,
                   help="inputs of activeeventnet_plus_fusion (default: what its weights were trained for)")
    p.add_argument("--frame-rate", type=positive_float, default=None, metavar="HZ",
                   help="APS rate activeeventnet_plus_fusion's frames are subsampled to (default: the training "
                        "run's, else 15)")
    p.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"],
                   help="auto (default): bf16 only on a CPU with AMX-BF16 or a bf16 CUDA device, else fp32")
    p.add_argument("--device", type=device, default="cpu", help="cpu (default), cuda, cuda:N or mps")
    p.add_argument("--figures", type=int_list, default="", help="comma-separated label indices to draw per sequence")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    import torch
    from tqdm import tqdm

    from .._errors import ShapeError
    from ..evaluation import EvalSettings, find_sequences, run_evaluation, write_reports
    from ..evaluation import FigureCollector, make_method

    weights = dict(args.weights)
    unused = sorted(set(weights) - set(args.methods))
    if unused:
        raise ShapeError(f"--weights names {', '.join(unused)}, which --methods does not run")
    methods = [make_method(name, max_disp=args.max_disp, weights=weights.get(name), precision=args.precision,
                           device=args.device, modality=args.modality, frame_rate_hz=args.frame_rate)
               for name in args.methods]
    figure_labels = args.figures
    settings = EvalSettings(window_us=args.window_us, max_labels=args.max_labels)
    out = Path(args.out)
    figures = FigureCollector(out / "figures", figure_labels) if figure_labels else None
    sequences = find_sequences(args.data, split=args.split, paper_variant=args.paper_variant)
    # per-label progress inside each run, on a terminal only (the run bar above stays one line in logs)
    labels = tqdm(desc="labels", unit="label", position=1, leave=False, disable=None)

    def on_prediction(sequence, method, index, recording, pred):
        labels.set_postfix_str(f"{sequence} · {method.name}", refresh=False)
        labels.update(1)
        if figures is not None:
            figures(sequence, method, index, recording, pred)

    try:
        rows = run_evaluation(sequences, methods, out, settings,
                              progress=lambda work: tqdm(work, desc="sequence × method", unit="run", position=0),
                              on_prediction=on_prediction)
    finally:
        labels.close()
    if figures is not None:
        figures.write()
    threads = torch.get_num_threads()
    csv_path, md_path = write_reports(rows, out, device=args.device, threads=threads, max_disp=settings.max_disp)
    print(md_path.read_text())
    print(f"wrote {csv_path} and {md_path}")
    return 0
