"""Paper-style result tables (CSV and Markdown) from the runner's rows."""

from __future__ import annotations

import csv
import math
import statistics
from collections import defaultdict
from pathlib import Path

from .._atomic import atomic_output
from ._runner import average_frames

#: Columns of ``results.csv``, in order (rates are fractions, ms is the median per label).
CSV_COLUMNS = ("sequence", "method", "epe", "rmse", "d1", "bad1", "bad2", "bad3", "density", "ms",
               "n_frames", "parameters", "device", "precision", "cpu", "threads")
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
            writer.writerow({**row, "threads": threads})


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
        summary = average_frames(fr)
        summary["ms"] = statistics.median(runtimes[k])
        out[k] = summary
    return out


def _table(title: str, header: list[str], lines: list[list[str]]) -> list[str]:
    out = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(line) + " |" for line in lines]
    return out + [""]


def _metric_cells(m: dict) -> list[str]:
    return [_fmt(m["epe"]), _fmt(m["rmse"]), _fmt(m["d1"]), _fmt(m["bad1"]), _fmt(m["bad2"]),
            _fmt(m["bad3"]), _fmt(m["density"]), _fmt(m["ms"], 1)]


_METRIC_HEADER = ["EPE", "RMSE", "D1-all", ">1px", ">2px", ">3px", "density", "ms"]


def markdown_report(rows: list[dict], *, device: str, threads: int, max_disp: float) -> str:
    """Markdown with an overall table, per-scenario tables and the per-sequence table.

    The header names the CPU (model and the flags that decide the precision) and the precision
    each learned method ran in.
    """
    from .._cpu import cpu_info

    methods = list(dict.fromkeys(r["method"] for r in rows))
    params = {r["method"]: r.get("parameters") for r in rows}
    lines = ["# Evaluation results", "",
             f"Errors over answered pixels with valid gt (0 < gt < {max_disp:g}), averaged over frames; "
             "density = answered / valid gt; ms = median per label after warm-up "
             f"on {device}, {threads} thread(s); CPU: {cpu_info().describe()}.", ""]
    precisions = {r["method"]: r["precision"] for r in rows if r.get("precision")}
    if precisions:
        lines += ["Precision: " + ", ".join(f"{m} {p}" for m, p in precisions.items()) + ".", ""]
    overall = group_rows(rows, lambda r: "all")
    lines += _table("Overall", ["method", *_METRIC_HEADER, "params"],
                    [[m, *_metric_cells(overall[("all", m)]), _fmt(params[m])] for m in methods])
    for key in SCENARIO_KEYS:
        groups = group_rows(rows, lambda r, key=key: r["meta"].get(key) if isinstance(r.get("meta"), dict) else None)
        values = list(dict.fromkeys(g for g, _ in groups))
        if len(values) < 2:
            continue
        lines += _table(f"By {key}", [key, "method", *_METRIC_HEADER],
                        [[str(v), m, *_metric_cells(groups[(v, m)])] for v in values for m in methods
                         if (v, m) in groups])
    lines += _table("Per sequence", ["sequence", "method", *_METRIC_HEADER],
                    [[r["sequence"], r["method"], *_metric_cells(r)] for r in rows])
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
