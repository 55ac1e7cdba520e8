"""Paper-style result tables (CSV and Markdown) from the runner's rows, in the fair protocol's views.

Every table shows the floor (one constant per frame, the median of its valid gt) and flags a method
whose dense EPE does not beat it; errors over no answered pixel print as "–".
"""

from __future__ import annotations

import csv
import math
import statistics
from collections import defaultdict
from pathlib import Path

from .._atomic import atomic_output
from ._runner import FLOOR, summarize

#: Columns of ``results.csv``, in order (rates are fractions, ms is the median per label).
CSV_COLUMNS = ("sequence", "method", "epe", "rmse", "d1", "bad1", "bad2", "bad3", "density", "ms",
               "n_frames", "common_epe", "common_d1", "common_bad3", "common_density", "dense_epe", "dense_d1",
               "dense_bad3", "dense_background_epe", "reference", "parameters", "device", "precision", "cpu",
               "threads")
#: The view columns of ``results.csv``: ``<view>_<metric>`` from a row's ``views``.
_VIEW_COLUMNS = tuple(c for c in CSV_COLUMNS if c.startswith(("common_", "dense_")))
#: Scenario fields of a sequence's ``meta.json`` that the per-scenario tables group by.
SCENARIO_KEYS = ("preset", "light", "motion", "projector", "scenario")


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


def write_csv(rows: list[dict], path, *, threads: int) -> None:
    """One row per (sequence, method) with :data:`CSV_COLUMNS` (replaces ``path`` atomically)."""
    with atomic_output(path, overwrite=True) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            views = {c: _view_value(row, c) for c in _VIEW_COLUMNS}
            writer.writerow({**row, **views, "threads": threads})


def _view_value(row: dict, column: str):
    view, metric = ("dense_background", column[len("dense_background_"):]) if column.startswith("dense_background_") \
        else column.split("_", 1)
    return row.get("views", {}).get(view, {}).get(metric)


def _plain(value) -> bool:
    """A value a table can group by: a string, a bool or a finite number (not a list, dict, None or NaN)."""
    if isinstance(value, float):
        return math.isfinite(value)
    return isinstance(value, (str, int))


def group_rows(rows: list[dict], key) -> dict:
    """Pool the frames of rows sharing ``key(row)`` per method: {(group, method): metrics}.

    Rows whose key is not a plain value (:func:`_plain`: e.g. a nested object of another tool's
    ``meta.json``, or None) are left out of the grouping.
    """
    frames = defaultdict(list)
    runtimes = defaultdict(list)
    for row in rows:
        group = key(row)
        if not _plain(group):
            continue
        frames[(group, row["method"])].extend(row["frames"])
        runtimes[(group, row["method"])].extend(f["ms"] for f in row["frames"])
    out = {}
    for k, fr in frames.items():
        summary = summarize(fr)
        summary["ms"] = statistics.median(runtimes[k])
        out[k] = summary
    return out


def _table(title: str, header: list[str], lines: list[list[str]], note: str = "") -> list[str]:
    out = [f"### {title}", ""] + ([note, ""] if note else [])
    out += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(line) + " |" for line in lines]
    return out + [""]


def _errors(m: dict, keys=("epe", "rmse", "d1", "bad1", "bad2", "bad3")) -> list[str]:
    """Error cells, "–" where the method answered no pixel."""
    return ["–" if not m.get("n_valid") else _fmt(m[k]) for k in keys]


def _metric_cells(m: dict) -> list[str]:
    return [*_errors(m), _fmt(m["density"]), _fmt(m["ms"], 1)]


_METRIC_HEADER = ["EPE", "RMSE", "D1-all", ">1px", ">2px", ">3px", "density", "ms"]


def _verdict(m: dict, floor: dict | None) -> str:
    """``"below floor"`` when the dense EPE does not beat the floor's, else the floor/method EPE ratio."""
    dense = m.get("views", {}).get("dense", {})
    if floor is None or not dense.get("n_valid"):
        return "–"
    floor_epe, epe = floor["views"]["dense"]["epe"], dense["epe"]
    if not epe < floor_epe:
        return "**below floor**"
    return f"{floor_epe / epe:.2f}×" if epe > 0 else "∞"


def _view_tables(groups: dict, methods: list[str], reference: str | None, label: str) -> list[str]:
    """Own-pixel, common-pixel and dense tables of one group of rows (``groups[method]`` = summary)."""
    floor = groups.get(FLOOR)
    order = [m for m in methods if m in groups]
    lines = _table(f"{label}: each method on its own answered pixels", ["method", *_METRIC_HEADER],
                   [[m, *_metric_cells(groups[m])] for m in order])
    if reference is not None:
        rows = [[m, *_errors(groups[m]["views"]["common"], ("epe", "d1", "bad1", "bad3")),
                 _fmt(groups[m]["views"]["common"]["density"])] for m in order if "common" in groups[m]["views"]]
        lines += _table(f"{label}: every method on the pixels {reference} answered",
                        ["method", "EPE", "D1-all", ">1px", ">3px", "share answered"], rows)
    rows = []
    for m in order:
        dense, background = groups[m]["views"]["dense"], groups[m]["views"]["dense_background"]
        filled = groups[m]["density"] < 1.0 and m != FLOOR
        rows.append([m + (" (filled)" if filled else ""), *_errors(dense, ("epe", "rmse", "d1", "bad3")),
                     _errors(background, ("epe",))[0] if filled else "=",
                     "–" if m == FLOOR else _verdict(groups[m], floor)])
    lines += _table(f"{label}: dense", ["method", "EPE", "RMSE", "D1-all", ">3px", "EPE, row-background fill",
                                        "floor EPE / EPE"], rows,
                    note="Semi-dense maps filled with the nearest answer in 2-D (and, second EPE, each row's "
                         "farther neighbour); dense maps as they are.")
    return lines


def markdown_report(rows: list[dict], *, device: str, threads: int, max_disp: float) -> str:
    """Markdown: the three views overall, the own-pixel view per scenario, and the per-sequence table.

    The header names the CPU (model and the flags that decide the precision) and the precision
    each learned method ran in.
    """
    from .._cpu import cpu_info

    methods = list(dict.fromkeys(r["method"] for r in rows))
    methods = [m for m in methods if m != FLOOR] + ([FLOOR] if FLOOR in methods else [])
    params = {r["method"]: r.get("parameters") for r in rows}
    reference = next((r.get("reference") for r in rows if r.get("reference")), None)
    lines = ["# Evaluation results", "",
             f"Errors over valid gt (0 < gt < {max_disp:g}), averaged over frames (every method on the same labels); "
             "density = answered / valid gt; ms = median per label after warm-up "
             f"on {device}, {threads} thread(s); CPU: {cpu_info().describe()}. "
             f"`{FLOOR}` = one constant per frame, the median of its valid gt (an oracle constant); a method "
             "whose dense EPE does not beat it is flagged.", ""]
    precisions = {r["method"]: r["precision"] for r in rows if r.get("precision")}
    if precisions:
        lines += ["Precision: " + ", ".join(f"{m} {p}" for m, p in precisions.items()) + ".", ""]
    overall = {m: v for (_, m), v in group_rows(rows, lambda r: "all").items()}
    lines += _view_tables(overall, methods, reference, "Overall")
    lines += _table("Parameters", ["method", "params"], [[m, _fmt(params[m])] for m in methods if m != FLOOR])
    for key in SCENARIO_KEYS:
        groups = group_rows(rows, lambda r, key=key: r.get("meta", {}).get(key))
        values = list(dict.fromkeys(g for g, _ in groups))
        if len(values) < 2:
            continue
        lines += _table(f"By {key} (own pixels)", [key, "method", *_METRIC_HEADER],
                        [[str(v), m, *_metric_cells(groups[(v, m)])] for v in values for m in methods
                         if (v, m) in groups])
    floors = {r["sequence"]: r for r in rows if r["method"] == FLOOR}
    per_sequence = []
    for r in rows:
        if r["method"] == FLOOR:
            continue
        common = r.get("views", {}).get("common")
        per_sequence.append([r["sequence"], r["method"], _errors(r, ("epe",))[0], _fmt(r["density"]),
                             _errors(common, ("epe",))[0] if common else "–",
                             _errors(r["views"]["dense"], ("epe",))[0],
                             _errors(floors[r["sequence"]], ("epe",))[0] if r["sequence"] in floors else "–",
                             _verdict(r, floors.get(r["sequence"]))])
    lines += _table("Per sequence (EPE)", ["sequence", "method", "own pixels", "density",
                                          f"on {reference}'s pixels" if reference else "common", "dense", "floor",
                                          "floor / dense"], per_sequence)
    return "\n".join(lines)


def write_reports(rows: list[dict], out_dir, *, device: str, threads: int, max_disp: float) -> tuple[Path, Path]:
    """Write ``results.csv`` and ``results.md`` into ``out_dir`` (each replaced atomically); returns both paths."""
    out = Path(out_dir)
    csv_path, md_path = out / "results.csv", out / "results.md"
    write_csv(rows, csv_path, threads=threads)
    text = markdown_report(rows, device=device, threads=threads, max_disp=max_disp)
    with atomic_output(md_path, overwrite=True) as tmp:
        tmp.write_text(text)
    return csv_path, md_path
