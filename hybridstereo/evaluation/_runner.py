"""Run disparity methods over sequences and score them with one protocol (DESIGN §7).

A *method* is any object with ``name``, ``num_bins`` (bins of history it reads),
``parameters`` (int or None), ``device`` (str) and
``predict(recording, t_us, window_us) -> float32 [H, W]`` (NaN = no answer).
The runner owns timing and scoring, so every method is measured the same way.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import time
from pathlib import Path
from typing import Iterable, Protocol

import numpy as np

from .._atomic import atomic_output
from .._cpu import cpu_info
from .._errors import ShapeError
from ..metrics import evaluate

ERROR_KEYS = ("epe", "rmse", "d1", "bad1", "bad2", "bad3")


class Method(Protocol):
    name: str
    num_bins: int
    parameters: int | None
    device: str

    def predict(self, recording, t_us: int, window_us: int) -> np.ndarray: ...


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    """How a dataset is scored.

    Attributes
    ----------
    window_us : int or None
        Bin length in µs; ``None`` takes the recording's label period.
    max_disp : float
        Ground-truth validity bound (the paper's protocol: 192).
    max_labels : int or None
        Evaluate at most this many labels per sequence (evenly spaced); ``None`` = all.
    warmup : int
        Predictions run once before timing starts (JIT, allocator, thread pools).
    figure_labels : tuple of int
        Label indices of each sequence for which a side-by-side figure is written.
    """

    window_us: int | None = None
    max_disp: float = 192.0
    max_labels: int | None = None
    warmup: int = 1
    figure_labels: tuple[int, ...] = ()

    def __post_init__(self):
        if self.window_us is not None and self.window_us <= 0:
            raise ShapeError(f"window_us must be positive, got {self.window_us}")
        if self.max_labels is not None and self.max_labels < 1:
            raise ShapeError(f"max_labels must be ≥ 1, got {self.max_labels}")
        if self.warmup < 0:
            raise ShapeError(f"warmup must be ≥ 0, got {self.warmup}")


def label_period_us(label_times_us: np.ndarray) -> int:
    """Median spacing of the label times in µs (the default bin length)."""
    if label_times_us.size < 2:
        raise ShapeError("cannot infer window_us from fewer than two labels; pass window_us")
    return int(np.median(np.diff(label_times_us)))


def _chosen_labels(label_times_us: np.ndarray, window_us: int, num_bins: int,
                   max_labels: int | None) -> np.ndarray:
    """Label indices whose ``num_bins`` bins of history start at or after t = 0."""
    usable = np.flatnonzero(label_times_us - num_bins * window_us >= 0)
    if max_labels is not None and usable.size > max_labels:
        usable = usable[np.linspace(0, usable.size - 1, max_labels).round().astype(int)]
    return usable


def average_frames(frames: list[dict]) -> dict:
    """Frame-averaged metrics, as ``metrics.evaluate(..., aggregate="frames")`` averages.

    Errors are averaged over frames with at least one answered pixel, density over
    frames with at least one valid gt pixel.
    """
    scored = [f for f in frames if f["n_valid"] > 0]
    with_gt = [f for f in frames if f["n_gt"] > 0]
    out = {k: (float(np.mean([f[k] for f in scored])) if scored else math.nan) for k in ERROR_KEYS}
    out["density"] = float(np.mean([f["density"] for f in with_gt])) if with_gt else 0.0
    out["n_valid"] = int(sum(f["n_valid"] for f in frames))
    out["n_gt"] = int(sum(f["n_gt"] for f in frames))
    out["n_frames"] = len(scored)
    return out


def evaluate_sequence(recording, method: Method, settings: EvalSettings, *, on_prediction=None) -> dict:
    """Score one method on one recording.

    ``on_prediction(index, pred)`` is called for every prediction (e.g. to draw figures);
    predictions are not kept, so memory stays bounded on long sequences.

    Returns
    -------
    dict
        ``frames``: per-label metric dicts (with ``index`` and ``ms``); ``summary``:
        frame-averaged metrics plus ``ms`` (median runtime after warm-up), ``window_us``.
    """
    times = recording.label_times_us
    window_us = settings.window_us or label_period_us(times)
    labels = _chosen_labels(times, window_us, method.num_bins, settings.max_labels)
    if labels.size == 0:
        raise ShapeError(f"no label has {method.num_bins} bins of {window_us} µs before it")
    for i in labels[: settings.warmup]:
        method.predict(recording, int(times[i]), window_us)
    frames = []
    for i in labels:
        start = time.perf_counter()
        pred = np.asarray(method.predict(recording, int(times[i]), window_us), dtype=np.float32)
        ms = (time.perf_counter() - start) * 1e3
        gt = recording.disparity(int(i))
        if pred.shape != gt.shape:
            raise ShapeError(f"method {method.name} returned shape {pred.shape}, gt has {gt.shape}")
        frame = evaluate(pred, gt, max_disp=settings.max_disp)
        frame.update(index=int(i), ms=ms)
        frames.append(frame)
        if on_prediction is not None:
            on_prediction(int(i), pred)
    summary = average_frames(frames)
    summary["ms"] = statistics.median(f["ms"] for f in frames)
    summary["window_us"] = window_us
    return {"frames": frames, "summary": summary}


def _atomic_write_text(path: Path, text: str) -> None:
    with atomic_output(path, overwrite=True) as tmp:
        tmp.write_text(text)


def result_key(method: Method, settings: EvalSettings) -> dict:
    """What a stored result depends on, as it reads back from JSON (see :func:`run_evaluation`)."""
    from .. import __version__

    key = {"method": getattr(method, "key", {}), "max_disp": settings.max_disp, "max_labels": settings.max_labels,
           "window_us": settings.window_us, "version": __version__}
    return json.loads(json.dumps(key, default=str))


def run_evaluation(recordings: Iterable[tuple[str, dict, object]], methods: list[Method], out_dir,
                   settings: EvalSettings = EvalSettings(), *, progress=None,
                   on_prediction=None) -> list[dict]:
    """Evaluate every method on every recording, resumably.

    Parameters
    ----------
    recordings : iterable of (name, meta, opener)
        ``opener()`` returns the recording (opened lazily, only when work remains).
    methods : list of Method
    out_dir : path
        ``out_dir/partial/<sequence>__<method>.json`` keeps finished pairs, so a
        rerun skips them, under a key of everything that changes the numbers (the
        method's ``key``: search range, weights SHA-256, precision ...; the settings'
        ``max_disp``, ``max_labels`` and ``window_us``; the library version): a pair
        stored under another key is computed again.
    progress : callable, optional
        Wraps the iterable of work items (e.g. ``tqdm``).
    on_prediction : callable, optional
        ``on_prediction(sequence, method, index, recording, pred)`` for each prediction
        (used to write figures).

    Returns
    -------
    list of dict
        One row per (sequence, method): ``sequence``, ``method`` and the summary metrics, the
        method's ``device`` and resolved ``precision`` (None for classical methods), the ``cpu`` model
        it ran on, plus the sequence's meta fields under ``meta``.
    """
    partial = Path(out_dir) / "partial"
    partial.mkdir(parents=True, exist_ok=True)
    work = [(name, meta, opener, m) for name, meta, opener in recordings for m in methods]
    rows = []
    opened: dict[str, object] = {}
    for name, meta, opener, method in (progress(work) if progress else work):
        path = partial / f"{name.replace('/', '__')}__{method.name}.json"
        key = result_key(method, settings)
        if path.is_file():
            try:
                saved = json.loads(path.read_text())
            except ValueError:
                saved = None  # a damaged file: computed again
            if isinstance(saved, dict) and saved.get("key") == key:
                rows.append(saved)
                continue
        if name not in opened:
            opened.clear()
            opened[name] = opener()
        recording = opened[name]
        hook = None
        if on_prediction is not None:
            def hook(index, pred, name=name, method=method, recording=recording):
                on_prediction(name, method, index, recording, pred)
        result = evaluate_sequence(recording, method, settings, on_prediction=hook)
        row = {"sequence": name, "method": method.name, **result["summary"],
               "parameters": method.parameters, "device": method.device,
               "precision": getattr(method, "precision", None), "cpu": cpu_info().model, "meta": meta,
               "frames": result["frames"], "key": key}
        _atomic_write_text(path, json.dumps(row, default=float))
        rows.append(row)
    return rows
