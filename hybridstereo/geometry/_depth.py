"""Disparity ↔ depth for a rectified rig: Z = f·B / d (DESIGN §2)."""

from __future__ import annotations

import numpy as np

from ._errors import CalibrationError


def check_rig(focal_px, baseline_m) -> tuple[float, float]:
    """``(focal_px, baseline_m)`` as floats; :class:`CalibrationError` unless both are positive and finite."""
    for name, v in (("focal_px", focal_px), ("baseline_m", baseline_m)):
        if not np.isscalar(v) or not np.isfinite(v) or not float(v) > 0:
            raise CalibrationError(f"{name} must be a positive finite number, got {v!r}")
    return float(focal_px), float(baseline_m)


def disparity_to_depth(disparity_px, *, focal_px: float, baseline_m: float) -> np.ndarray:
    """Depth in metres of a rectified disparity map, ``Z = focal_px · baseline_m / d``.

    Parameters
    ----------
    disparity_px : array_like, any shape
        Disparity in pixels; NaN, ±inf, 0 and negative values are invalid.
    focal_px : float
        Rectified focal length in pixels.
    baseline_m : float
        Baseline in metres.

    Returns
    -------
    depth_m : ndarray, same shape, float32
        Depth in metres, NaN where the disparity is invalid (≤ 0 or not finite).
        The input is never modified.
    """
    f, b = check_rig(focal_px, baseline_m)
    d = np.asarray(disparity_px, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    depth = np.full(d.shape, np.nan, dtype=np.float64)
    np.divide(f * b, d, out=depth, where=valid)
    return depth.astype(np.float32)


def depth_to_disparity(depth_m, *, focal_px: float, baseline_m: float) -> np.ndarray:
    """Disparity in pixels of a depth map in metres, ``d = focal_px · baseline_m / Z``.

    Parameters
    ----------
    depth_m : array_like, any shape
        Depth in metres; NaN, ±inf, 0 and negative values are invalid.
    focal_px : float
        Rectified focal length in pixels.
    baseline_m : float
        Baseline in metres.

    Returns
    -------
    disparity_px : ndarray, same shape, float32
        NaN where the depth is invalid (≤ 0 or not finite).
    """
    f, b = check_rig(focal_px, baseline_m)
    z = np.asarray(depth_m, dtype=np.float64)
    valid = np.isfinite(z) & (z > 0)
    disp = np.full(z.shape, np.nan, dtype=np.float64)
    np.divide(f * b, z, out=disp, where=valid)
    return disp.astype(np.float32)
