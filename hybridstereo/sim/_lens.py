"""Lens distortion of the simulated cameras: OpenCV's radial-tangential (radtan, plumb-bob) model.

A point at normalised undistorted coordinates (x, y) = (X/Z, Y/Z) is imaged at the normalised
distorted coordinates

    x_d = x·R + 2·p1·x·y + p2·(r² + 2x²),   y_d = y·R + p1·(r² + 2y²) + 2·p2·x·y,
    R = 1 + k1·r² + k2·r⁴ + k3·r⁶,   r² = x² + y²,

and at raw pixel (fx·x_d + cx, fy·y_d + cy) (``cv2.projectPoints`` with coefficients
``(k1, k2, p1, p2, k3)``). The renderer needs the inverse: the ray of every raw pixel, which
:func:`undistort_normalized` gives by Newton's method on the 2 × 2 Jacobian (exact to ~1e-15,
where ``cv2.undistortPoints`` stops after a few fixed-point iterations by default).
"""

from __future__ import annotations

import math

import numpy as np

from ._errors import SimulationError

#: Largest reprojection error (px) of the inverse accepted before the distortion is called not invertible.
_MAX_RESIDUAL_PX = 1e-6


def distort_normalized(x, y, coeffs) -> tuple[np.ndarray, np.ndarray]:
    """Normalised distorted coordinates of normalised undistorted ones (radtan, OpenCV order).

    Parameters
    ----------
    x, y : array_like
        Undistorted normalised coordinates X/Z, Y/Z.
    coeffs : sequence of 5 float
        ``(k1, k2, p1, p2, k3)``.
    """
    k1, k2, p1, p2, k3 = coeffs
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def undistort_normalized(xd, yd, coeffs, *, max_iter: int = 50) -> tuple[np.ndarray, np.ndarray, float]:
    """Invert :func:`distort_normalized` by Newton's method.

    Parameters
    ----------
    xd, yd : array_like
        Distorted normalised coordinates.
    coeffs : sequence of 5 float
        ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    x, y : ndarray
        Undistorted normalised coordinates.
    residual : float
        Largest ``|distort(x, y) − (xd, yd)|`` left (normalised units).
    """
    k1, k2, p1, p2, k3 = coeffs
    xd = np.asarray(xd, dtype=np.float64)
    yd = np.asarray(yd, dtype=np.float64)
    x, y = xd.copy(), yd.copy()
    for _ in range(max_iter):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dradial = 2.0 * k1 + r2 * (4.0 * k2 + 6.0 * k3 * r2)  # (dR/dx) / x
        fx = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd
        fy = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd
        jxx = radial + dradial * x * x + 2.0 * p1 * y + 6.0 * p2 * x
        jxy = dradial * x * y + 2.0 * p1 * x + 2.0 * p2 * y
        jyy = radial + dradial * y * y + 6.0 * p1 * y + 2.0 * p2 * x
        det = jxx * jyy - jxy * jxy
        with np.errstate(divide="ignore", invalid="ignore"):
            dx = (jyy * fx - jxy * fy) / det
            dy = (jxx * fy - jxy * fx) / det
        x = x - dx
        y = y - dy
        step = np.max(np.abs(dx) + np.abs(dy)) if dx.size else 0.0
        if not np.isfinite(step) or step < 1e-15:
            break
    ex, ey = distort_normalized(x, y, coeffs)
    res = np.hypot(ex - xd, ey - yd)
    residual = float(np.max(res)) if res.size else 0.0
    if not math.isfinite(residual):
        residual = math.inf
    return x, y, residual


def check_distortion(name: str, value, *, width: int, height: int, focal_px: float):
    """Validate ``value`` (None or 4/5 radtan coefficients) for a sensor; the normalised 5-tuple or None.

    Raises :class:`SimulationError` naming ``name`` and the value when the coefficients are not
    4 or 5 finite numbers, or when the distortion is not one-to-one over the sensor (the radial
    profile turns back before it reaches the image corner, or the sensor border cannot be
    undistorted exactly).
    """
    if value is None:
        return None
    try:
        coeffs = tuple(float(v) for v in value)
        numeric = all(not isinstance(v, (bool, str, bytes)) for v in value)
    except (TypeError, ValueError) as exc:
        raise SimulationError(f"{name} must be None or 4 or 5 numbers (k1, k2, p1, p2[, k3]), got {value!r}") from exc
    if not numeric or len(coeffs) not in (4, 5):
        raise SimulationError(f"{name} must be None or 4 or 5 numbers (k1, k2, p1, p2[, k3]), got {value!r}")
    if not all(math.isfinite(v) for v in coeffs):
        raise SimulationError(f"{name} must be finite numbers, got {value!r}")
    if len(coeffs) == 4:
        coeffs = coeffs + (0.0,)
    if not any(coeffs):
        return coeffs
    k1, k2, _, _, k3 = coeffs
    # the principal point is the sensor centre: every corner is at the same distorted radius
    r_corner = math.hypot((width - 1) / 2.0, (height - 1) / 2.0) / focal_px
    r = np.linspace(0.0, 4.0 * r_corner, 8001)
    r2 = r * r
    g = r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))
    reach = np.flatnonzero(g >= r_corner)
    if not reach.size or np.any(np.diff(g[:reach[0] + 1]) <= 0):
        turn = int(np.argmax(np.diff(g) <= 0)) if np.any(np.diff(g) <= 0) else len(r) - 1
        raise SimulationError(
            f"{name} = {value!r} is not one-to-one over the sensor: the radial distortion r·(1 + k1·r² + k2·r⁴ + "
            f"k3·r⁶) stops growing at r = {r[turn]:.3f} before it reaches the image corner (r_d = {r_corner:.3f}); "
            "use coefficients of a real lens (|k1| ≲ 0.5)")
    # the sensor border (where the distortion is strongest) must invert exactly
    xs = np.concatenate([np.arange(width), np.arange(width), np.zeros(height), np.full(height, width - 1.0)])
    ys = np.concatenate([np.zeros(width), np.full(width, height - 1.0), np.arange(height), np.arange(height)])
    _, _, residual = undistort_normalized((xs - (width - 1) / 2.0) / focal_px, (ys - (height - 1) / 2.0) / focal_px,
                                          coeffs)
    if not residual * focal_px <= _MAX_RESIDUAL_PX:
        raise SimulationError(
            f"{name} = {value!r} cannot be inverted at the sensor border (reprojection error {residual * focal_px:.3g} "
            "px); the tangential terms p1, p2 are too large for this field of view")
    return coeffs


def pixel_rays(width: int, height: int, focal_px: float, coeffs) -> np.ndarray:
    """Normalised undistorted direction ``(X/Z, Y/Z)`` of every raw pixel centre.

    Parameters
    ----------
    width, height : int
    focal_px : float
        Principal point at the sensor centre ``((W − 1)/2, (H − 1)/2)``.
    coeffs : sequence of 5 float
        Radtan ``(k1, k2, p1, p2, k3)``.

    Returns
    -------
    rays : ndarray, shape (H, W, 2), float64, C-contiguous
    """
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float64)
    x, y, residual = undistort_normalized((xx - (width - 1) / 2.0) / focal_px, (yy - (height - 1) / 2.0) / focal_px,
                                          coeffs)
    if not residual * focal_px <= _MAX_RESIDUAL_PX:
        raise SimulationError(f"lens distortion {tuple(coeffs)!r} cannot be inverted on the sensor "
                              f"(reprojection error {residual * focal_px:.3g} px)")
    return np.ascontiguousarray(np.stack([x, y], axis=-1))
