"""Small known-answer stereo event pairs for tests, examples and the first demo.

This is not the simulator (:mod:`hybridstereo.sim` models optics and the sensor);
it is the exact, minimal case: a blinking random-dot pattern attached to a surface
with a given left-view disparity map, so that every left event at (x, y) has its
right twin at (round(x - d), y) at the same time.
"""

from __future__ import annotations

import numpy as np

from ._errors import ShapeError
from .events import EventStream


def slanted_plane_disparity(height: int = 260, width: int = 346, *, d0: float = 12.0,
                            dx: float = 0.02, dy: float = 0.01) -> np.ndarray:
    """Disparity of a slanted plane, ``d = d0 + dx·x + dy·y`` (pixels).

    Returns
    -------
    disparity : ndarray, shape (height, width), float32
    """
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    return (d0 + dx * xx + dy * yy).astype(np.float32)


def blinking_dot_pair(disparity: np.ndarray, *, duration_us: int = 50_000, f_mod_hz: float = 60.0,
                      dot_density: float = 0.15, jitter_us: float = 50.0, noise_hz: float = 0.0,
                      rng=None) -> tuple[EventStream, EventStream, np.ndarray]:
    """Left/right event streams of a modulated dot pattern seen with a known disparity.

    Every dot pixel of the left view fires at each of the ``2·f_mod_hz``
    transitions per second of a square-wave projector (ON at rising, OFF at
    falling edges); its right twin sits at ``(round(x - d), y)``.

    Parameters
    ----------
    disparity : ndarray, shape (H, W)
        Left-view disparity in pixels (≥ 0).
    duration_us : int
        Length of the recording in µs.
    dot_density : float
        Fraction of left pixels that carry a dot.
    jitter_us : float
        Standard deviation of per-event timestamp jitter (µs).
    noise_hz : float
        Uniform background-activity rate per pixel (events/s), independent per camera.
    rng : int or numpy.random.Generator, optional

    Returns
    -------
    left, right : EventStream
    gt : ndarray, shape (H, W), float32
        ``disparity`` with NaN where the right twin falls outside the sensor or no
        dot exists there (events only carry information at dots).
    """
    disparity = np.asarray(disparity, dtype=np.float64)
    if disparity.ndim != 2:
        raise ShapeError(f"disparity: expected [H, W], found shape {disparity.shape}")
    rng = np.random.default_rng(rng)
    height, width = disparity.shape
    dots = rng.random((height, width)) < dot_density
    ys, xs = np.nonzero(dots)
    xr = np.rint(xs - disparity[ys, xs]).astype(np.int64)
    visible = (xr >= 0) & (xr < width)
    ys, xs, xr = ys[visible], xs[visible], xr[visible]

    half_period_us = 1e6 / (2.0 * f_mod_hz)
    edges = np.arange(half_period_us / 2, duration_us, half_period_us)
    polarity = (np.arange(edges.size) % 2 == 0).astype(np.uint8)  # rising edge first → ON

    def camera(columns: np.ndarray) -> EventStream:
        n_dots, n_edges = columns.size, edges.size
        t = (edges[None, :] + rng.normal(0.0, jitter_us, (n_dots, n_edges))).ravel()
        x = np.repeat(columns, n_edges)
        y = np.repeat(ys, n_edges)
        p = np.tile(polarity, n_dots)
        n_noise = rng.poisson(noise_hz * height * width * duration_us * 1e-6)
        t = np.concatenate([t, rng.uniform(0, duration_us, n_noise)])
        x = np.concatenate([x, rng.integers(0, width, n_noise)])
        y = np.concatenate([y, rng.integers(0, height, n_noise)])
        p = np.concatenate([p, rng.integers(0, 2, n_noise).astype(np.uint8)])
        t = np.clip(np.rint(t), 0, duration_us - 1).astype(np.int64)
        order = np.argsort(t, kind="stable")
        return EventStream.from_arrays(x=x[order], y=y[order], t=t[order], p=p[order], width=width, height=height)

    gt = np.full((height, width), np.nan, dtype=np.float32)
    gt[ys, xs] = disparity[ys, xs]
    return camera(xs), camera(xr), gt
