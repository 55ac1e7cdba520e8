"""Densifying semi-dense disparity (the fixed fillers of the fair protocol, DESIGN §7) and the floor.

A semi-dense method scored on its own pixels can look good by answering little; scored dense after a
fixed, simple filler it meets dense methods on all pixels. Two fixed fillers: the nearest answered pixel
in 2-D, and the row-background fill (each hole of a row takes the smaller, i.e. farther, of the two
answered disparities beside it: holes next to objects are usually background seen by one camera only).
A third, guided by an image, spreads answers along the image's regions and stops at its edges
(OpenCV-contrib's ``cv2.ximgproc`` fast global smoother as a normalised convolution).
The floor is one constant per frame: the median of its valid ground truth (an oracle constant a method
must beat to have learned anything).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .._errors import ShapeError


def _map(name: str, disparity) -> np.ndarray:
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise ShapeError(f"{name}: expected one disparity map [H, W], found shape {d.shape}")
    return d


def fill_nearest(disparity) -> np.ndarray:
    """``[H, W]`` float32 with every NaN replaced by the nearest finite pixel (Euclidean); all-NaN stays NaN."""
    d = _map("disparity", disparity)
    holes = ~np.isfinite(d)
    if not holes.any() or holes.all():
        return d.copy()
    _, (rows, cols) = ndimage.distance_transform_edt(holes, return_indices=True)
    return d[rows, cols]


def fill_background(disparity) -> np.ndarray:
    """``[H, W]`` float32: each hole of a row takes the smaller finite disparity on either side of it
    (the one side where the other is missing); rows with no answer take the nearest fill."""
    d = _map("disparity", disparity)
    height, width = d.shape
    finite = np.isfinite(d)
    cols = np.broadcast_to(np.arange(width), d.shape)
    last = np.maximum.accumulate(np.where(finite, cols, -1), axis=1)  # nearest answered column to the left
    nxt = np.minimum.accumulate(np.where(finite, cols, width)[:, ::-1], axis=1)[:, ::-1]  # ... to the right
    rows = np.arange(height)[:, None]
    left = np.where(last >= 0, d[rows, np.clip(last, 0, width - 1)], np.nan)
    right = np.where(nxt < width, d[rows, np.clip(nxt, 0, width - 1)], np.nan)
    out = np.where(finite, d, np.fmin(left, right)).astype(np.float32)
    if not np.isfinite(out).all():
        out = np.where(np.isfinite(out), out, fill_nearest(d))
    return out


def fill_guided(disparity, guide, *, smoothness: float = 500.0, sigma_colour: float = 3.0) -> np.ndarray:
    """``[H, W]`` float32 with every NaN filled from the answered pixels of its ``guide`` region.

    The edge-aware fast global smoother (``cv2.ximgproc.fastGlobalSmootherFilter``, Min et al. 2014)
    is applied to the answers (0 at holes) and to the answered mask; their ratio is a normalised
    convolution that does not leak across the guide's edges. Answered pixels are kept as they are;
    pixels the smoother cannot reach (no answer in the image) take the nearest fill.

    Parameters
    ----------
    disparity : array_like, shape (H, W)
        NaN = no answer.
    guide : array_like, shape (H, W) or (H, W, 3), uint8
        The left image (an APS frame, a reconstruction or an event image mapped to uint8).
    smoothness : float
        The smoother's λ (> 0): larger spreads answers farther.
    sigma_colour : float
        Guide intensity difference (8-bit levels, > 0) at which the smoothing stops.
    """
    import cv2

    d = _map("disparity", disparity)
    g = np.asarray(guide)
    if g.dtype != np.uint8 or g.shape[:2] != d.shape or g.ndim not in (2, 3) or (g.ndim == 3 and g.shape[2] != 3):
        raise ShapeError(f"guide: expected uint8 [H, W] or [H, W, 3] with H, W = {d.shape}, found {g.dtype} {g.shape}")
    for name, v in (("smoothness", smoothness), ("sigma_colour", sigma_colour)):
        if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, bool) or not 0 < v < np.inf:
            raise ShapeError(f"{name}: expected a positive finite number, found {v!r}")
    answered = np.isfinite(d)
    if answered.all() or not answered.any():
        return d.copy()
    g = np.ascontiguousarray(g)
    weight = cv2.ximgproc.fastGlobalSmootherFilter(g, answered.astype(np.float32), float(smoothness),
                                                   float(sigma_colour))
    total = cv2.ximgproc.fastGlobalSmootherFilter(g, np.where(answered, d, 0).astype(np.float32), float(smoothness),
                                                  float(sigma_colour))
    reached = weight > 1e-3
    filled = np.where(reached, total / np.where(reached, weight, 1.0), fill_nearest(d))
    return np.where(answered, d, filled).astype(np.float32)


def oracle_constant(gt, *, max_disp: float = 192) -> float:
    """The floor's disparity: the median of ``gt``'s valid pixels (finite, ``0 < gt < max_disp``); NaN if none."""
    g = _map("gt", gt)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(g) & (g > 0) & (g < max_disp)
    return float(np.median(g[valid])) if valid.any() else float("nan")
