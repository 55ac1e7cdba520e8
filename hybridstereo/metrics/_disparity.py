"""Disparity and depth errors, KITTI / paper definitions (DESIGN §7)."""

from __future__ import annotations

import math

import numpy as np

from .._errors import ShapeError

#: Keys of :func:`evaluate`'s result (error rates are fractions in [0, 1]).
METRIC_KEYS = ("epe", "rmse", "d1", "bad1", "bad2", "bad3", "density")
_AGGREGATES = ("frames", "pixels")
#: Default depth ranges (metres) of :func:`evaluate_depth`, suited to a ~6 cm baseline indoors.
DEFAULT_DEPTH_RANGES_M = ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, math.inf))


def _stack(name: str, array) -> np.ndarray:
    arr = np.asarray(array)
    if arr.dtype.kind not in "fiub":
        raise ShapeError(f"{name}: expected a numeric array, found dtype {arr.dtype}")
    if arr.ndim not in (2, 3):
        raise ShapeError(f"{name}: expected [H, W] or [N, H, W], found shape {arr.shape}")
    arr = arr.astype(np.float64)
    return arr[None] if arr.ndim == 2 else arr


def _prepare(pred, gt, max_disp, mask):
    p, g = _stack("pred", pred), _stack("gt", gt)
    if p.shape != g.shape:
        raise ShapeError(f"pred has shape {np.shape(pred)} but gt has shape {np.shape(gt)}; they must match")
    if not np.isscalar(max_disp) or not float(max_disp) > 0:
        raise ShapeError(f"max_disp must be a positive number, got {max_disp!r}")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(g) & (g > 0) & (g < float(max_disp))
    if mask is not None:
        m = np.asarray(mask)
        if m.dtype != np.bool_:
            raise ShapeError(f"mask: expected a bool array (True = evaluate), found dtype {m.dtype}")
        if m.shape == g.shape[1:]:
            m = np.broadcast_to(m, g.shape)
        if m.shape != g.shape:
            raise ShapeError(f"mask has shape {np.asarray(mask).shape}, expected {np.shape(gt)} or {g.shape[1:]}")
        valid = valid & m
    answered = valid & np.isfinite(p)
    return p, g, valid, answered


def _scores(e: np.ndarray, g: np.ndarray) -> dict:
    """Errors of one set of answered pixels (``e = pred − gt``); NaN when empty."""
    if e.size == 0:
        return {k: math.nan for k in ("epe", "rmse", "d1", "bad1", "bad2", "bad3")}
    a = np.abs(e)
    return {
        "epe": float(a.mean()),
        "rmse": float(np.sqrt(np.mean(e * e))),
        "d1": float(np.mean((a > 3.0) & (a > 0.05 * g))),
        "bad1": float(np.mean(a > 1.0)),
        "bad2": float(np.mean(a > 2.0)),
        "bad3": float(np.mean(a > 3.0)),
    }


def _frame_result(p, g, valid, answered) -> dict:
    n_gt = int(valid.sum())
    n = int(answered.sum())
    out = _scores(p[answered] - g[answered], g[answered])
    out["density"] = n / n_gt if n_gt else 0.0
    out["n_valid"] = n
    out["n_gt"] = n_gt
    return out


def evaluate(pred, gt, *, max_disp: float = 192, mask=None, per_frame: bool = False,
             aggregate: str = "frames"):
    """Disparity errors of ``pred`` against ``gt`` (DESIGN §7).

    Valid pixels have finite gt with ``0 < gt < max_disp`` (gt 0 or NaN is
    invalid; ``max_disp`` is the evaluation bound, 192 in the paper's protocol)
    and, when given, ``mask`` True. Errors use the *answered* pixels: valid pixels
    whose prediction is finite (a semi-dense method may answer NaN), with
    ``e = pred − gt``:

    - ``epe`` = mean |e| (px); ``rmse`` = sqrt(mean e²) (px);
    - ``d1`` = fraction with |e| > 3 **and** |e| > 0.05·gt (KITTI D1-all);
    - ``bad1``, ``bad2``, ``bad3`` = fraction with |e| > 1, 2, 3 px;
    - ``density`` = answered / valid pixels (0 when there is no valid pixel);
    - ``n_valid`` = answered pixels, ``n_gt`` = valid pixels (summed over frames).

    With no answered pixel the errors are NaN and the density 0.

    Parameters
    ----------
    pred, gt : array_like, shape (H, W) or (N, H, W)
        Disparity in pixels (float; NaN invalid; gt 0 also invalid).
    max_disp : float
        Only gt strictly below it is evaluated.
    mask : array_like of bool, shape (H, W) or (N, H, W), optional
        Pixels to evaluate (e.g. non-occluded); a (H, W) mask applies to every frame.
    per_frame : bool
        Return a list with one result per frame instead of one result.
    aggregate : {"frames", "pixels"}
        How N frames combine. ``"frames"`` (default, the paper's protocol): each
        metric is computed per frame, then averaged over the frames that have at
        least one answered pixel (``density`` over the frames that have at least
        one valid pixel). ``"pixels"``: all frames' answered pixels are pooled as
        one set (KITTI-style), so frames with more pixels weigh more.

    Returns
    -------
    dict or list of dict
        Keys ``epe, rmse, d1, bad1, bad2, bad3, density, n_valid, n_gt`` (floats;
        the two counts are ints); with ``aggregate="frames"`` also ``n_frames``
        (frames averaged for the errors).

    Examples
    --------
    >>> import numpy as np
    >>> gt = np.array([[10.0, 20.0, 0.0, 100.0]])      # 0 = invalid
    >>> pred = np.array([[11.0, 24.0, 5.0, np.nan]])   # NaN = not answered
    >>> r = evaluate(pred, gt)
    >>> r["epe"], r["d1"], r["bad3"], round(r["density"], 3)
    (2.5, 0.5, 0.5, 0.667)
    """
    if aggregate not in _AGGREGATES:
        raise ShapeError(f"aggregate must be one of {_AGGREGATES}, got {aggregate!r}")
    p, g, valid, answered = _prepare(pred, gt, max_disp, mask)
    frames = [_frame_result(p[i], g[i], valid[i], answered[i]) for i in range(p.shape[0])]
    if per_frame:
        return frames
    if aggregate == "pixels" or len(frames) == 1:
        out = _frame_result(p, g, valid, answered)
        if aggregate == "frames":
            out["n_frames"] = int(out["n_valid"] > 0)
        return out
    scored = [f for f in frames if f["n_valid"] > 0]
    with_gt = [f for f in frames if f["n_gt"] > 0]
    out = {k: (float(np.mean([f[k] for f in scored])) if scored else math.nan)
           for k in ("epe", "rmse", "d1", "bad1", "bad2", "bad3")}
    out["density"] = float(np.mean([f["density"] for f in with_gt])) if with_gt else 0.0
    out["n_valid"] = int(sum(f["n_valid"] for f in frames))
    out["n_gt"] = int(sum(f["n_gt"] for f in frames))
    out["n_frames"] = len(scored)
    return out


def evaluate_depth(pred_disp, gt_disp, *, focal_px: float, baseline_m: float, max_disp: float = 192,
                   mask=None, ranges_m=DEFAULT_DEPTH_RANGES_M) -> dict:
    """Depth-space errors of a disparity prediction, ``Z = focal_px · baseline_m / d``.

    Pixels are selected as in :func:`evaluate` (valid gt, ``0 < gt < max_disp``,
    mask); a prediction answers when it is finite and > 0 (d ≤ 0 has no depth).
    All frames' pixels are pooled.

    Parameters
    ----------
    pred_disp, gt_disp : array_like, shape (H, W) or (N, H, W)
        Disparity in pixels.
    focal_px : float
        Rectified focal length in pixels.
    baseline_m : float
        Baseline in metres.
    ranges_m : sequence of (float, float)
        Half-open gt depth ranges ``[lo, hi)`` in metres for the per-range errors.

    Returns
    -------
    dict
        ``abs_rel`` = mean |Zp − Zg| / Zg; ``sq_rel`` = mean (Zp − Zg)² / Zg;
        ``rmse_m`` = sqrt(mean (Zp − Zg)²); ``mae_m`` = mean |Zp − Zg|;
        ``density``; ``n_valid``; ``by_range``: a list of dicts with ``range_m``,
        ``n_valid``, ``abs_rel``, ``rmse_m``, ``mae_m`` per range (NaN when empty).
    """
    from ..geometry import check_rig

    f, b = check_rig(focal_px, baseline_m)
    p, g, valid, _ = _prepare(pred_disp, gt_disp, max_disp, mask)
    with np.errstate(invalid="ignore"):
        answered = valid & np.isfinite(p) & (p > 0)
    zp = f * b / p[answered]
    zg = f * b / g[answered]

    def errs(a, b):
        if a.size == 0:
            return {"abs_rel": math.nan, "sq_rel": math.nan, "rmse_m": math.nan, "mae_m": math.nan}
        d = a - b
        return {"abs_rel": float(np.mean(np.abs(d) / b)), "sq_rel": float(np.mean(d * d / b)),
                "rmse_m": float(np.sqrt(np.mean(d * d))), "mae_m": float(np.mean(np.abs(d)))}

    n_gt = int(valid.sum())
    out = errs(zp, zg)
    out["density"] = int(answered.sum()) / n_gt if n_gt else 0.0
    out["n_valid"] = int(answered.sum())
    by_range = []
    for lo_hi in ranges_m:
        if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
            raise ShapeError(f"ranges_m: each range must be (lo, hi) with lo < hi, got {lo_hi!r}")
        lo, hi = float(lo_hi[0]), float(lo_hi[1])
        sel = (zg >= lo) & (zg < hi)
        r = errs(zp[sel], zg[sel])
        by_range.append({"range_m": (lo, hi), "n_valid": int(sel.sum()), "abs_rel": r["abs_rel"],
                         "rmse_m": r["rmse_m"], "mae_m": r["mae_m"]})
    out["by_range"] = by_range
    return out
