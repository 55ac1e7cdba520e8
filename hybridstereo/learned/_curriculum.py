"""Curriculum data: random-dot / stroke-textured piecewise-planar scenes rendered straight to event images.

A cheap, unlimited source of stereo pairs whose only cue is matching: the first training stage
(issue: "force matching first"). Each sample is a scene of slanted planes (a far background and
``min_objects``–``max_objects`` rectangles or ellipses in front of it; where surfaces overlap the
nearest, i.e. the largest disparity, is seen). Every scene spans a wide range of disparities on
purpose: the networks aggregate with BatchNorm over disparity channels, and with a batch of 4 scenes
that are each nearly one disparity the batch statistics couple the samples so strongly that the
aggregation could not learn even from a perfect one-hot cost volume (measured: loss 4–8 px after 300
steps with one disparity per sample, 1.2 px falling with one per 4×8 block), textured with projector-like dots (mostly single pixels, some blobs) and a few
edge strokes. Both views sample one texture: the left view at its pixel centres, the right view at
``x = x_r + d_R(x_r)`` with ``d_R`` the right view's visible disparity (a z-buffer splat of the left
surfaces at 1/4 px), so matches are exact to 1/8 px and occlusions are real; right pixels no left
surface reaches get fresh dots. Per bin every texture element fires or not and takes a polarity,
the same in both views (one physical dot); each camera adds its own missed events, noise events and
hot pixels. Output: paper-image class codes (0 white, 1 ON, 2 OFF; OFF overwrites ON, as
:func:`~hybridstereo.representations.paper_image`) and the dense left-view disparity.

Everything is a pure function of the generator passed in, so a sample is reproducible from its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._errors import ModelSettingsError

#: Horizontal supersampling of the texture and the disparity (1/4 px).
_SUPER = 4
#: Version of the scene generator: training checkpoints record it, and a run resumes only under the
#: same version (2: scenes that span a wide disparity range).
CURRICULUM_VERSION = 2


@dataclass(frozen=True)
class CurriculumSettings:
    """Ranges the random scenes are drawn from.

    Attributes
    ----------
    max_disp : int
        Network range (px); scene disparities stay in ``[min_disp, 0.85·max_disp]``.
    min_disp : float
        Smallest disparity (px).
    dot_density : (float, float)
        Range of the fraction of pixels covered by dots.
    min_objects, max_objects : int
        Foreground planes per scene (uniform in that range).
    miss_rate : (float, float)
        Range of the per-bin probability that a texture element does not fire.
    noise_rate : (float, float)
        Range of the per-pixel, per-bin probability of a noise event (each camera on its own).
    camera_miss_rate : (float, float)
        Range of each camera's own per-event miss probability (on top of ``miss_rate``).
    hot_pixels : bool
        Each camera gets up to one hot pixel per 2000 (always firing, fixed polarity).
    """

    max_disp: int = 96
    min_disp: float = 1.0
    dot_density: tuple = (0.06, 0.3)
    min_objects: int = 8
    max_objects: int = 24
    miss_rate: tuple = (0.0, 0.3)
    noise_rate: tuple = (0.0, 0.03)
    camera_miss_rate: tuple = (0.0, 0.1)
    hot_pixels: bool = True

    def __post_init__(self):
        if not (isinstance(self.max_disp, int) and 8 <= self.max_disp <= 1024):
            raise ModelSettingsError(f"max_disp must be an integer in [8, 1024], got {self.max_disp!r}")
        if not 0 < self.min_disp < 0.3 * self.max_disp:
            raise ModelSettingsError(f"min_disp must be in (0, 0.3·max_disp), got {self.min_disp!r}")
        if not 0 <= self.min_objects <= self.max_objects:
            raise ModelSettingsError(f"need 0 <= min_objects <= max_objects, got {self.min_objects}, {self.max_objects}")


def _planes(rng, height, width, settings: CurriculumSettings) -> np.ndarray:
    """Visible disparity ``[H, W·S]`` of a random piecewise-planar scene, on the 1/S px grid."""
    top = 0.85 * settings.max_disp
    ys = np.arange(height, dtype=np.float64)[:, None]
    xs = np.arange(width * _SUPER, dtype=np.float64)[None, :] / _SUPER  # sample k sits at x = k / S (px)
    # log-uniform depth: small disparities (far) as common as large ones (near)
    base = float(np.exp(rng.uniform(np.log(settings.min_disp), np.log(top * 0.35))))
    slope_x, slope_y = rng.uniform(-0.04, 0.04, size=2) * min(1.0, base / 8)
    disparity = base + slope_x * (xs - width / 2) + slope_y * (ys - height / 2)
    disparity = np.broadcast_to(disparity, (height, width * _SUPER)).copy()
    for _ in range(int(rng.integers(settings.min_objects, settings.max_objects + 1))):
        d0 = float(np.exp(rng.uniform(np.log(max(base, settings.min_disp)), np.log(top))))
        sx, sy = rng.uniform(-0.06, 0.06, size=2) * min(1.0, d0 / 8)
        cy, cx = rng.uniform(0, height), rng.uniform(0, width)
        hy, hx = rng.uniform(0.04, 0.25) * height, rng.uniform(0.04, 0.25) * width
        if rng.random() < 0.5:
            inside = (np.abs(ys - cy) < hy) & (np.abs(xs - cx) < hx)
        else:
            inside = ((ys - cy) / hy) ** 2 + ((xs - cx) / hx) ** 2 < 1.0
        plane = d0 + sx * (xs - cx) + sy * (ys - cy)
        disparity = np.where(inside, np.maximum(disparity, plane), disparity)
    return np.clip(disparity, settings.min_disp, top).astype(np.float32)


def _stamp(ids, centres_y, centres_x, radii, labels):
    """Write ``labels`` into ``ids`` ``[H, W·S]`` (sample k at x = k / S) inside discs (px) around the centres."""
    height, width_s = ids.shape
    reach = int(np.ceil(radii.max())) if radii.size else 0
    cy, cx = np.rint(centres_y).astype(np.int64), np.rint(centres_x * _SUPER).astype(np.int64)
    for dy in range(-reach, reach + 1):
        for dxs in range(-reach * _SUPER, reach * _SUPER + 1):
            y, xs = cy + dy, cx + dxs
            inside = ((y - centres_y) ** 2 + (xs / _SUPER - centres_x) ** 2 <= radii ** 2) & \
                     (y >= 0) & (y < height) & (xs >= 0) & (xs < width_s)
            ids[y[inside], xs[inside]] = labels[inside]


def _texture(rng, height, width, density: float) -> np.ndarray:
    """Texture element labels ``[H, W·S]`` (0 = none): dots and strokes, 1-based ids."""
    ids = np.zeros((height, width * _SUPER), dtype=np.int32)
    n_dots = int(density * height * width / 1.3)
    kind = rng.random(n_dots)
    radii = np.where(kind < 0.7, 0.55, np.where(kind < 0.95, 0.85, rng.uniform(1.2, 2.2, n_dots)))
    _stamp(ids, rng.uniform(-0.5, height - 0.5, n_dots), rng.uniform(-0.5, width - 0.5, n_dots), radii,
           np.arange(1, n_dots + 1, dtype=np.int32))
    next_id = n_dots + 1
    for _ in range(int(rng.integers(0, 9))):  # edge strokes: chains of small discs sharing one id
        length = rng.uniform(10, 0.6 * max(height, width))
        angle = rng.uniform(0, np.pi)
        y0, x0 = rng.uniform(0, height), rng.uniform(0, width)
        steps = np.arange(0, length, 0.3)
        ys, xs = y0 + steps * np.sin(angle), x0 + steps * np.cos(angle)
        _stamp(ids, ys, xs, np.full(steps.size, 0.5), np.full(steps.size, next_id, dtype=np.int32))
        next_id += 1
    return ids


def _right_view(ids_hr: np.ndarray, disparity_hr: np.ndarray, width: int):
    """Right-view texture labels ``[H, W]`` and a mask of right pixels no left surface reaches."""
    height = ids_hr.shape[0]
    xs = np.arange(width * _SUPER, dtype=np.float32)[None, :] / _SUPER
    target = np.rint(xs - disparity_hr).astype(np.int64)
    rows = np.broadcast_to(np.arange(height)[:, None], target.shape)
    ok = (target >= 0) & (target < width)
    visible = np.full((height, width), -np.inf, dtype=np.float32)
    np.maximum.at(visible, (rows[ok], target[ok]), disparity_hr[ok])  # z-buffer: the nearest surface wins
    reached = np.isfinite(visible)
    source = np.rint((np.arange(width)[None, :] + np.where(reached, visible, 0.0)) * _SUPER)
    source = np.clip(source.astype(np.int64), 0, width * _SUPER - 1)
    right = np.take_along_axis(ids_hr, source, axis=1)
    return np.where(reached, right, 0), ~reached


def _codes(ids, fire, off, miss, noise, hot, rng):
    """Class codes ``[H, W]`` of one camera and bin: texture events, own misses, noise, hot pixels."""
    lit = (ids > 0) & fire[ids] & (rng.random(ids.shape) >= miss)
    code = np.where(lit, np.where(off[ids], 2, 1), 0).astype(np.uint8)
    spurious = rng.random(ids.shape) < noise
    code[spurious] = rng.integers(1, 3, int(spurious.sum()), dtype=np.uint8)
    code[hot[0]] = hot[1]
    return code


def _given(disparity, height: int, width: int) -> np.ndarray:
    d = np.asarray(disparity, dtype=np.float64)
    if d.shape != (height, width) or not np.isfinite(d).all() or d.min() < 0:
        raise ModelSettingsError(f"disparity: expected finite values ≥ 0 of shape {(height, width)}, got shape {d.shape}")
    xs = np.arange(width * _SUPER) / _SUPER
    return np.stack([np.interp(xs, np.arange(width), row) for row in d]).astype(np.float32)


def render_pair(rng: np.random.Generator, height: int, width: int, *, num_bins: int = 1,
                settings: CurriculumSettings = CurriculumSettings(), disparity=None):
    """One random scene as ``(left_codes, right_codes, disparity)``.

    ``disparity`` (``[H, W]`` px, optional): the left-view disparity to render instead of random planes
    (a constant shift, a slanted plane; interpolated linearly along rows at 1/4 px).

    Returns
    -------
    left_codes, right_codes : ndarray, shape (num_bins, height, width), uint8
        Paper-image class codes (0 white, 1 ON, 2 OFF) of ``num_bins`` bins of a static scene.
    disparity : ndarray, shape (height, width), float32
        Dense left-view disparity (px), in ``[min_disp, 0.85·max_disp]`` (or the one given).
    """
    if height < 8 or width < 8:
        raise ModelSettingsError(f"curriculum images must be at least 8×8, got {height}×{width}")
    disparity_hr = _planes(rng, height, width, settings) if disparity is None else _given(disparity, height, width)
    density = rng.uniform(*settings.dot_density)
    ids_hr = _texture(rng, height, width, density)
    left_ids = ids_hr[:, ::_SUPER]
    right_ids, unreached = _right_view(ids_hr, disparity_hr, width)
    first_new = int(ids_hr.max()) + 1
    fresh = unreached & (rng.random(unreached.shape) < density)  # disoccluded or beyond the left view
    right_ids = np.where(fresh, first_new + np.arange(fresh.size).reshape(fresh.shape), right_ids)
    n_ids = first_new + fresh.size
    miss = rng.uniform(*settings.miss_rate)
    off_share = rng.uniform(0.4, 0.75)
    cameras = []
    for _ in range(2):
        n_hot = int(rng.integers(0, max(1, height * width // 2000) + 1)) if settings.hot_pixels else 0
        hot = ((rng.integers(0, height, n_hot), rng.integers(0, width, n_hot)),
               rng.integers(1, 3, n_hot, dtype=np.uint8))
        cameras.append((rng.uniform(*settings.noise_rate), rng.uniform(*settings.camera_miss_rate), hot))
    left, right = (np.empty((num_bins, height, width), dtype=np.uint8) for _ in range(2))
    for b in range(num_bins):
        fire = rng.random(n_ids) >= miss
        off = rng.random(n_ids) < off_share
        for out, ids, (noise, own_miss, hot) in ((left, left_ids, cameras[0]), (right, right_ids, cameras[1])):
            out[b] = _codes(ids, fire, off, own_miss, noise, hot, rng)
    return left, right, np.ascontiguousarray(disparity_hr[:, ::_SUPER])
