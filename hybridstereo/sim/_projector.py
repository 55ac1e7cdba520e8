"""IR dot projector: pseudo-random dot pattern, intrinsics and modulation in time."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._settings import ProjectorSettings

_PATTERN_PX_PER_DEG = 8.0
_SHADOW_TO_CAMERA = 0.5


@dataclass(frozen=True, eq=False)
class DotPattern:
    """The projected image and the projector's pinhole intrinsics.

    Attributes
    ----------
    image : ndarray, shape (Hp, Wp), float32
        Relative radiance in [0, 1]: 1 at a dot centre, ``background`` between dots.
    fx, fy, cx, cy : float
        Pinhole intrinsics of ``image`` (pixels); the field of view is the projector's.
    """

    image: np.ndarray
    fx: float
    fy: float
    cx: float
    cy: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape


def _intrinsics(fov_deg: tuple[float, float], px_per_deg: float) -> tuple[int, int, float, float, float, float]:
    w = int(round(fov_deg[0] * px_per_deg))
    h = int(round(fov_deg[1] * px_per_deg))
    fx = (w / 2.0) / math.tan(math.radians(fov_deg[0]) / 2.0)
    fy = (h / 2.0) / math.tan(math.radians(fov_deg[1]) / 2.0)
    return w, h, fx, fy, (w - 1) / 2.0, (h - 1) / 2.0


def make_dot_pattern(settings: ProjectorSettings, rng=None) -> DotPattern:
    """Pseudo-random Gaussian dots spread uniformly over the projector's image plane.

    Parameters
    ----------
    settings : ProjectorSettings
    rng : int or numpy.random.Generator, optional

    Returns
    -------
    DotPattern
    """
    rng = np.random.default_rng(rng)
    w, h, fx, fy, cx, cy = _intrinsics(settings.fov_deg, _PATTERN_PX_PER_DEG)
    img = np.zeros((h, w), dtype=np.float32)
    sigma = settings.dot_sigma_deg * math.radians(1.0) * fx
    radius = int(math.ceil(3 * sigma))
    xs = rng.uniform(0, w - 1, settings.n_dots)
    ys = rng.uniform(0, h - 1, settings.n_dots)
    ox, oy = np.meshgrid(np.arange(-radius, radius + 1), np.arange(-radius, radius + 1))
    px = np.floor(xs)[:, None] + ox.ravel()[None, :]
    py = np.floor(ys)[:, None] + oy.ravel()[None, :]
    val = np.exp(-((px - xs[:, None]) ** 2 + (py - ys[:, None]) ** 2) / (2 * sigma * sigma))
    ok = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    flat = (py[ok] * w + px[ok]).astype(np.int64)
    np.maximum.at(img.reshape(-1), flat, val[ok].astype(np.float32))
    img = settings.background + (1.0 - settings.background) * img
    img.flags.writeable = False
    return DotPattern(img.astype(np.float32), fx, fy, cx, cy)


def shadow_map_intrinsics(settings: ProjectorSettings, camera_focal_px: float
                          ) -> tuple[int, int, float, float, float, float]:
    """(width, height, fx, fy, cx, cy) of the projector's depth (shadow) map.

    Its angular resolution is half the camera's (``0.5 · focal_px`` pixels a radian); the
    shadow test takes the farthest of 2 × 2 texels, so edges stay sharp at the camera's scale.
    """
    px_per_deg = max(0.5, _SHADOW_TO_CAMERA * camera_focal_px * math.pi / 180.0)
    return _intrinsics(settings.fov_deg, px_per_deg)


def square_edges(settings: ProjectorSettings, t0_s: float, t1_s: float) -> np.ndarray:
    """Switching times of the square wave inside the open interval ``(t0_s, t1_s)``.

    The projector turns on at ``(k + 1/4) / f_mod`` and off ``duty / f_mod`` later (k ∈ ℤ),
    so the sequence starts dark and the first rising edge is at a quarter period.

    Returns
    -------
    t_s : ndarray, shape (n,), float64, sorted
    """
    f = settings.f_mod_hz
    k0 = math.floor(t0_s * f - 0.25 - settings.duty) - 1
    k1 = math.ceil(t1_s * f) + 1
    k = np.arange(k0, k1 + 1, dtype=np.float64)
    edges = np.concatenate([(k + 0.25) / f, (k + 0.25 + settings.duty) / f])
    edges = np.sort(edges[(edges > t0_s) & (edges < t1_s)])
    return edges


def modulation(settings: ProjectorSettings, t_s) -> np.ndarray:
    """Projector output in [0, 1] at ``t_s`` (square: 0/1 per :func:`square_edges`; sine: 0 at t = 0).

    Parameters
    ----------
    t_s : float or ndarray

    Returns
    -------
    m : ndarray (float64), shape of ``t_s``
    """
    t = np.asarray(t_s, dtype=np.float64)
    if not settings.enabled:
        return np.zeros_like(t)
    phase = t * settings.f_mod_hz - 0.25
    if settings.modulation == "square":
        return ((phase - np.floor(phase)) < settings.duty).astype(np.float64)
    return 0.5 * (1.0 - np.cos(2.0 * math.pi * settings.f_mod_hz * t))
