"""Run disparity methods over sequences and score them with one protocol (DESIGN §7).

A *method* is any object with ``name``, ``num_bins`` (bins of history it reads),
``parameters`` (int or None), ``device`` (str) and
``predict(recording, t_us, window_us) -> float32 [H, W]`` (NaN = no answer).
The runner owns timing and scoring, so every method is measured the same way: on the same labels
(those every method of the run has history for), and in the fair protocol's views of every frame
(:data:`VIEWS`): each method on its own answered pixels (the top-level metrics), on the pixels the
reference method answered (``"common"``), and dense (``"dense"`` = semi-dense maps filled by the
nearest answer in 2-D, ``"dense_background"`` = by the row-background fill; a dense map is scored as
it is). Each sequence also gets a ``floor`` row: one constant per frame, the median of its valid
ground truth.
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
from ..metrics import evaluate, fill_background, fill_nearest, oracle_constant

ERROR_KEYS = ("epe", "rmse", "d1", "bad1", "bad2", "bad3")
#: Views of the fair protocol besides the own-pixel scores (see the module docstring).
VIEWS = ("common", "dense", "dense_background")
#: Name of the floor row (one constant per frame: the median of the frame's valid ground truth).
FLOOR = "floor"
#: Version of the scoring: a stored result of another version is computed again.
PROTOCOL_VERSION = 2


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
    reference : str or None
        Method whose answered pixels define the ``"common"`` view (when it is among the methods run).
    """

    window_us: int | None = None
    max_disp: float = 192.0
    max_labels: int | None = None
    warmup: int = 1
    figure_labels: tuple[int, ...] = ()
    reference: str | None = "census_pattern"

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


def score_views(pred: np.ndarray, gt: np.ndarray, *, max_disp: float, reference_mask=None) -> dict:
    """The own-pixel metrics of one frame (:func:`hybridstereo.metrics.evaluate`) plus ``views``:
    ``common`` (on ``reference_mask``'s pixels, when given), ``dense`` and ``dense_background``."""
    own = evaluate(pred, gt, max_disp=max_disp)
    views = {}
    if reference_mask is not None:
        views["common"] = evaluate(pred, gt, max_disp=max_disp, mask=reference_mask)
    if np.isnan(pred).any():
        views["dense"] = evaluate(fill_nearest(pred), gt, max_disp=max_disp)
        views["dense_background"] = evaluate(fill_background(pred), gt, max_disp=max_disp)
    else:
        views["dense"] = views["dense_background"] = dict(own)
    return {**own, "views": views}


def summarize(frames: list[dict]) -> dict:
    """Frame averages of the own-pixel metrics and of every view the frames hold (``views``)."""
    summary = average_frames(frames)
    names = [v for v in VIEWS if frames and all(v in f.get("views", {}) for f in frames)]
    summary["views"] = {v: average_frames([f["views"][v] for f in frames]) for v in names}
    return summary


def evaluate_sequence(recording, method: Method, settings: EvalSettings, *, on_prediction=None,
                      history_bins: int = 1, reference_masks: dict | None = None, is_reference: bool = False) -> dict:
    """Score one method on one recording.

    ``on_prediction(index, pred)`` is called for every prediction (e.g. to draw figures);
    predictions are not kept, so memory stays bounded on long sequences.

    Parameters
    ----------
    history_bins : int
        Labels are those with at least ``max(history_bins, method.num_bins)`` bins of history (the run
        passes its largest ``num_bins``, so every method is scored on the same labels).
    reference_masks : dict, optional
        Label index → ``[H, W]`` bool mask of the reference's answered pixels (the ``common`` view).
    is_reference : bool
        This method is the reference: its own answered pixels are its ``common`` view, and they are
        returned per label (``masks``).

    Returns
    -------
    dict
        ``frames``: per-label metric dicts (with ``index``, ``ms`` and ``views``); ``summary``:
        frame-averaged metrics and views plus ``ms`` (median runtime after warm-up), ``window_us``;
        ``masks`` with ``is_reference``.
    """
    times = recording.label_times_us
    window_us = settings.window_us or label_period_us(times)
    labels = _chosen_labels(times, window_us, max(history_bins, method.num_bins), settings.max_labels)
    if labels.size == 0:
        raise ShapeError(f"no label has {method.num_bins} bins of {window_us} µs before it")
    for i in labels[: settings.warmup]:
        method.predict(recording, int(times[i]), window_us)
    frames, masks = [], {}
    for i in labels:
        start = time.perf_counter()
        pred = np.asarray(method.predict(recording, int(times[i]), window_us), dtype=np.float32)
        ms = (time.perf_counter() - start) * 1e3
        gt = recording.disparity(int(i))
        if pred.shape != gt.shape:
            raise ShapeError(f"method {method.name} returned shape {pred.shape}, gt has {gt.shape}")
        if is_reference:
            mask = masks[int(i)] = np.isfinite(pred)
        else:
            mask = None if reference_masks is None else reference_masks.get(int(i))
        frame = score_views(pred, gt, max_disp=settings.max_disp, reference_mask=mask)
        frame.update(index=int(i), ms=ms)
        frames.append(frame)
        if on_prediction is not None:
            on_prediction(int(i), pred)
    summary = summarize(frames)
    summary["ms"] = statistics.median(f["ms"] for f in frames)
    summary["window_us"] = window_us
    return {"frames": frames, "summary": summary, **({"masks": masks} if is_reference else {})}


def floor_frames(recording, settings: EvalSettings, *, history_bins: int = 1,
                 reference_masks: dict | None = None) -> list[dict]:
    """Per-label scores of the floor: every pixel gets the median of the frame's valid gt."""
    times = recording.label_times_us
    window_us = settings.window_us or label_period_us(times)
    frames = []
    for i in _chosen_labels(times, window_us, history_bins, settings.max_labels):
        gt = recording.disparity(int(i))
        constant = np.full(gt.shape, oracle_constant(gt, max_disp=settings.max_disp), dtype=np.float32)
        mask = None if reference_masks is None else reference_masks.get(int(i))
        frame = score_views(constant, gt, max_disp=settings.max_disp, reference_mask=mask)
        frame.update(index=int(i), ms=0.0, constant=float(constant.flat[0]))
        frames.append(frame)
    return frames


def _save_masks(path: Path, masks: dict) -> None:
    indices = np.array(sorted(masks), dtype=np.int64)
    stack = np.stack([masks[i] for i in indices]) if indices.size else np.zeros((0, 1, 1), bool)
    with atomic_output(path, overwrite=True) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, indices=indices, shape=np.array(stack.shape), packed=np.packbits(stack, axis=None))


def _load_masks(path: Path) -> dict | None:
    try:
        with np.load(path) as data:
            shape = tuple(int(v) for v in data["shape"])
            stack = np.unpackbits(data["packed"], count=int(np.prod(shape))).reshape(shape).astype(bool)
            return {int(i): m for i, m in zip(data["indices"], stack)}
    except (OSError, KeyError, ValueError):
        return None


def _atomic_write_text(path: Path, text: str) -> None:
    with atomic_output(path, overwrite=True) as tmp:
        tmp.write_text(text)


def result_key(method: Method, settings: EvalSettings, *, reference: str | None = None,
               history_bins: int = 1) -> dict:
    """What a stored result depends on, as it reads back from JSON (see :func:`run_evaluation`)."""
    from .. import __version__

    key = {"method": getattr(method, "key", {}), "max_disp": settings.max_disp, "max_labels": settings.max_labels,
           "window_us": settings.window_us, "version": __version__, "protocol": PROTOCOL_VERSION,
           "reference": reference, "history_bins": history_bins}
    return json.loads(json.dumps(key, default=str))


def _stored(path: Path, key: dict):
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
    except ValueError:
        return None  # a damaged file: computed again
    return saved if isinstance(saved, dict) and saved.get("key") == key else None


def run_evaluation(recordings: Iterable[tuple[str, dict, object]], methods: list[Method], out_dir,
                   settings: EvalSettings = EvalSettings(), *, progress=None,
                   on_prediction=None) -> list[dict]:
    """Evaluate every method on every recording, resumably, with the fair protocol's views.

    Every method is scored on the same labels: those with history for the run's largest
    ``num_bins``. The reference method (``settings.reference``, when among ``methods``) runs first
    on each sequence; its answered pixels define every method's ``common`` view. Each sequence also
    gets a :data:`FLOOR` row (method ``"floor"``, no parameters).

    Parameters
    ----------
    recordings : iterable of (name, meta, opener)
        ``opener()`` returns the recording (opened lazily, only when work remains).
    methods : list of Method
    out_dir : path
        ``out_dir/partial/<sequence>__<method>.json`` keeps finished pairs (and the reference's
        answered pixels, ``….masks.npz``), so a rerun skips them, under a key of everything that
        changes the numbers (the method's ``key``: search range, weights SHA-256, precision ...; the
        settings' ``max_disp``, ``max_labels`` and ``window_us``; the reference; the history the
        labels need; the library and protocol versions): a pair stored under another key is
        computed again.
    progress : callable, optional
        Wraps the iterable of work items (e.g. ``tqdm``).
    on_prediction : callable, optional
        ``on_prediction(sequence, method, index, recording, pred)`` for each prediction
        (used to write figures).

    Returns
    -------
    list of dict
        One row per (sequence, method) and a floor row per sequence: ``sequence``, ``method`` and the
        summary metrics (own pixels) with ``views``, the method's ``device`` and resolved
        ``precision`` (None for classical methods), the ``cpu`` model it ran on, ``reference``, plus
        the sequence's meta fields under ``meta``.
    """
    partial = Path(out_dir) / "partial"
    partial.mkdir(parents=True, exist_ok=True)
    names = [m.name for m in methods]
    reference = settings.reference if settings.reference in names else None
    ordered = sorted(methods, key=lambda m: m.name != reference)  # the reference first
    history_bins = max((m.num_bins for m in methods), default=1)
    recordings = list(recordings)
    work = [(name, meta, opener, m) for name, meta, opener in recordings for m in ordered]
    rows = []
    opened: dict[str, object] = {}
    masks: dict[str, dict] = {}

    def recording_of(name, opener):
        if name not in opened:
            opened.clear()
            opened[name] = opener()
        return opened[name]

    for name, meta, opener, method in (progress(work) if progress else work):
        stem = partial / f"{name.replace('/', '__')}__{method.name}"
        key = result_key(method, settings, reference=reference, history_bins=history_bins)
        is_reference = method.name == reference
        saved = _stored(stem.with_suffix(".json"), key)
        if saved is not None and is_reference:
            stored_masks = _load_masks(stem.with_suffix(".masks.npz"))
            saved = saved if stored_masks is not None else None
            if saved is not None:
                masks[name] = stored_masks
        if saved is not None:
            rows.append(saved)
            continue
        recording = recording_of(name, opener)
        hook = None
        if on_prediction is not None:
            def hook(index, pred, name=name, method=method, recording=recording):
                on_prediction(name, method, index, recording, pred)
        result = evaluate_sequence(recording, method, settings, on_prediction=hook, history_bins=history_bins,
                                   reference_masks=masks.get(name), is_reference=is_reference)
        if is_reference:
            masks[name] = result["masks"]
            _save_masks(stem.with_suffix(".masks.npz"), result["masks"])
        row = {"sequence": name, "method": method.name, **result["summary"],
               "parameters": method.parameters, "device": method.device,
               "precision": getattr(method, "precision", None), "cpu": cpu_info().model, "meta": meta,
               "reference": reference, "frames": result["frames"], "key": key}
        _atomic_write_text(stem.with_suffix(".json"), json.dumps(row, default=float))
        rows.append(row)
    for name, meta, opener in recordings:  # the floor: from the ground truth alone (cheap, not stored)
        frames = floor_frames(recording_of(name, opener), settings, history_bins=history_bins,
                              reference_masks=masks.get(name))
        rows.append({"sequence": name, "method": FLOOR, **summarize(frames), "ms": 0.0, "parameters": None,
                     "device": "-", "precision": None, "cpu": cpu_info().model, "meta": meta,
                     "reference": reference, "frames": frames})
    return rows
