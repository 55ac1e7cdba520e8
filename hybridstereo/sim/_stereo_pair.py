"""A real rectified stereo pair with ground-truth disparity as the scene of an active event recording.

The left disparity gives every left pixel a 3-D point (Z = f·B/d on the simulated rig); the
projector's pattern is computed on those points (with shadows from a projector depth map)
and carried to the right view by the true disparity (z-buffered), so the pattern lands on the
surface consistently in both views. Ambient irradiance is each view's own grey image.
Right pixels that no left pixel reaches (occluded in the left view) get no pattern.

The bundled pair is ``skimage.data.stereo_motorcycle()`` (Middlebury 2014): keep it for
tests and evaluation only, never for training.
"""

from __future__ import annotations

import math

import numpy as np

from ._errors import ShapeError, SimulationError
from ._projector import make_dot_pattern, shadow_map_intrinsics
from ._render import ViewSample
from ._settings import RigSettings, SimulationSettings


def motorcycle_settings(*, duration_s: float = 1.0, seed: int = 0, width: int = 346, light: str = "normal",
                        projector=True, motion: str = "static", median_depth_m: float = 1.2,
                        **overrides) -> SimulationSettings:
    """Settings for :func:`stereo_pair_source` on the Middlebury motorcycle pair (500 × 741 scaled to ``width``).

    The focal length keeps the DAVIS346 field of view; the baseline is chosen so that the
    pair's median disparity corresponds to ``median_depth_m`` (the projector's working range).
    """
    import skimage.data

    height = int(round(500 * width / 741))
    disp = skimage.data.stereo_motorcycle()[2]
    median_d = float(np.median(disp[np.isfinite(disp)])) * width / 741
    focal = 340.608 * width / 346
    rig = RigSettings(width=width, height=height, focal_px=focal, baseline_m=median_d * median_depth_m / focal)
    return SimulationSettings.from_preset("static", duration_s=duration_s, seed=seed, light=light,
                                          projector=projector, motion=motion, rig=rig, **overrides)


class StereoPairSource:
    """View source built from a rectified pair and its left disparity (see module docstring).

    With a distorted rig (:attr:`RigSettings.is_distorted`) the views are resampled through
    each lens (raw pixel → its undistorted position in the rectified image, bilinear, border
    clamped); the ground truth stays in the rectified frame.

    Parameters
    ----------
    left, right : ndarray, shape (H0, W0) or (H0, W0, 3)
        Rectified images (any numeric range; normalised to albedo in [0.02, 0.98]).
    disparity : ndarray, shape (H0, W0)
        Left-view disparity in pixels of the input images; non-finite or ≤ 0 = unknown.
    settings : SimulationSettings
        Rig (the pair is resized to ``rig.width × rig.height``), projector, seed, light.
    ambient : float
        Ambient irradiance at ``light="normal"``.
    shift_px : float
        Amplitude of a small horizontal image vibration (both views, px); 0 = static.
    shift_hz : float
        Its frequency.
    name : str
    """

    def __init__(self, left, right, disparity, settings: SimulationSettings, *, ambient: float = 1.0,
                 shift_px: float = 0.0, shift_hz: float = 5.0, name: str = "stereo_pair"):
        from skimage.transform import resize

        from ._camera import philox
        from ._settings import LOW_LIGHT_FACTOR

        left, right, disp = (np.asarray(a, dtype=np.float64) for a in (left, right, disparity))
        if left.ndim == 3:
            left = left[..., :3].mean(axis=2)
        if right.ndim == 3:
            right = right[..., :3].mean(axis=2)
        if left.shape != right.shape or left.shape != disp.shape or left.ndim != 2:
            raise ShapeError(f"left, right, disparity: expected equal [H, W] shapes, found {left.shape}, "
                             f"{right.shape}, {disp.shape}")
        rig = settings.rig
        self.rig, self.settings, self.name = rig, settings, name
        h, w = rig.height, rig.width
        scale = w / left.shape[1]
        lo, hi = np.percentile(np.concatenate([left.ravel(), right.ravel()]), [0.5, 99.5])
        norm = lambda img: np.clip(0.02 + 0.96 * (img - lo) / max(hi - lo, 1e-12), 0.02, 0.98)  # noqa: E731
        self._albedo = np.stack([resize(norm(left), (h, w), anti_aliasing=True),
                                 resize(norm(right), (h, w), anti_aliasing=True)])
        valid = np.isfinite(disp) & (disp > 0)
        d0 = np.where(valid, disp, 0.0)
        dv = resize(d0, (h, w), order=0, anti_aliasing=False) * scale
        vv = resize(valid.astype(float), (h, w), order=0, anti_aliasing=False) > 0.5
        self._disp_left = np.where(vv & (dv > 0), dv, np.nan)
        ambient_level = ambient * (LOW_LIGHT_FACTOR if settings.light == "low" else 1.0)
        pj = settings.projector
        pattern = make_dot_pattern(pj, philox(settings.seed, 0, 7))
        # 3-D points of left pixels on the simulated rig
        f, B = rig.focal_px, rig.baseline_m
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        Z = f * B / self._disp_left
        X = (xx - rig.cx) * Z / f
        Y = (yy - rig.cy) * Z / f
        pts = np.stack([X, Y, Z], axis=-1)
        gx = np.gradient(pts, axis=1)
        gy = np.gradient(pts, axis=0)
        nrm = np.cross(gx, gy)
        nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True) + 1e-12
        q = pts - np.asarray(pj.offset_m)
        r2 = (q ** 2).sum(-1)
        with np.errstate(invalid="ignore"):
            cos = np.abs((nrm * q).sum(-1)) / np.sqrt(r2)
        cos = np.where(np.isfinite(cos), cos, 1.0)  # next to unknown depth: take the surface as facing
        # projector shadows from a projector depth map of the point cloud (min z per texel)
        sw, sh, sfx, sfy, scx, scy = shadow_map_intrinsics(pj, rig.focal_px)
        ok = np.isfinite(Z) & (q[..., 2] > 1e-6)
        with np.errstate(invalid="ignore", divide="ignore"):
            su = np.rint(sfx * q[..., 0] / q[..., 2] + scx)
            sv = np.rint(sfy * q[..., 1] / q[..., 2] + scy)
        inside = ok & (su >= 0) & (su < sw) & (sv >= 0) & (sv < sh)
        smap = np.full(sh * sw, np.inf)
        flat = (sv[inside] * sw + su[inside]).astype(np.int64)
        np.minimum.at(smap, flat, q[..., 2][inside])
        lit = np.zeros((h, w), dtype=bool)
        lit[inside] = q[..., 2][inside] <= smap[flat] * 1.01 + 2e-3
        with np.errstate(invalid="ignore", divide="ignore"):
            pu = pattern.fx * q[..., 0] / q[..., 2] + pattern.cx
            pv = pattern.fy * q[..., 1] / q[..., 2] + pattern.cy
        ph, pw = pattern.shape
        lit &= (pu >= 0) & (pu <= pw - 1) & (pv >= 0) & (pv <= ph - 1)
        from scipy.ndimage import map_coordinates

        pat = np.zeros((h, w))
        pat[lit] = map_coordinates(pattern.image.astype(np.float64), [pv[lit], pu[lit]], order=1)
        power = pj.power if pj.enabled else 0.0
        irr_left = np.where(lit, power * pat * cos / np.where(lit, r2, 1.0), 0.0)  # surface irradiance
        # carry to the right view by the true disparity, nearest surface (largest d) wins
        xr = np.rint(xx - self._disp_left)
        fin = np.isfinite(xr) & (xr >= 0) & (xr < w)
        idx_r = (yy[fin] * w + xr[fin]).astype(np.int64)
        best = np.full(h * w, -np.inf)
        np.maximum.at(best, idx_r, self._disp_left[fin])
        near = np.zeros((h, w), dtype=bool)
        near[fin] = self._disp_left[fin] >= best[idx_r] - 1e-9
        # one left pixel owns each right pixel (the last of equally near ones), and only it keeps its label
        src = fin & near
        dst = (yy[src] * w + xr[src]).astype(np.int64)
        owner = np.full(h * w, -1, dtype=np.int64)
        owner[dst] = np.flatnonzero(src.ravel())
        wins = np.zeros(h * w, dtype=bool)
        wins[owner[owner >= 0]] = True
        wins = wins.reshape(h, w)
        irr_right = np.zeros(h * w)
        irr_right[dst] = irr_left[src]
        self._gt = np.where(wins, self._disp_left, np.nan).astype(np.float32)
        self._depth = np.where(np.isfinite(self._gt), Z, np.nan).astype(np.float32)
        self._ambient = (ambient_level * self._albedo).astype(np.float32)
        self._projector = np.stack([irr_left * self._albedo[0],
                                    irr_right.reshape(h, w) * self._albedo[1]]).astype(np.float32)
        self._depth2 = np.stack([self._depth, np.full((h, w), np.nan, dtype=np.float32)])
        self._ids = np.zeros((2, h, w), dtype=np.int32)
        self.shift_px, self.shift_hz = float(shift_px), float(shift_hz)
        self.is_static = self.shift_px == 0.0
        self.n_renders = 0
        # a distorted rig sees the rectified views through its lenses: each raw pixel samples the
        # rectified image at its undistorted position (clamped at the border)
        self._raw_coords = None
        if rig.is_distorted:
            from ._lens import pixel_rays

            self._raw_coords = []
            for cam in (0, 1):
                rays = pixel_rays(w, h, f, rig.distortion(cam))
                self._raw_coords.append((rays[..., 1] * f + rig.cy, rays[..., 0] * f + rig.cx))
            self._rect_ambient, self._rect_projector = self._ambient, self._projector
            self._ambient, self._projector = self._to_raw(0.0)
            self._depth2 = np.stack([self._lens_view(self._depth, 0, 0.0, order=0, mode="constant", cval=np.nan),
                                     self._depth2[1]])

    def _lens_view(self, img: np.ndarray, cam: int, dx: float, **kw) -> np.ndarray:
        """``img`` (rectified frame, shifted right by ``dx`` px) as raw camera ``cam`` sees it."""
        from scipy.ndimage import map_coordinates

        yr, xr = self._raw_coords[cam]
        return map_coordinates(img.astype(np.float64), [yr, xr - dx], **kw).astype(np.float32)

    def _to_raw(self, dx: float) -> tuple[np.ndarray, np.ndarray]:
        kw = dict(order=1, mode="nearest")
        return (np.stack([self._lens_view(self._rect_ambient[c], c, dx, **kw) for c in (0, 1)]),
                np.stack([self._lens_view(self._rect_projector[c], c, dx, **kw) for c in (0, 1)]))

    def _shift(self, t_s: float) -> float:
        return self.shift_px * math.sin(2 * math.pi * self.shift_hz * t_s)

    def sample(self, t_s: float) -> ViewSample:
        """Both views at ``t_s`` (shifted sideways by the vibration, bilinearly)."""
        self.n_renders += 1
        dx = self._shift(t_s)
        if dx == 0.0:
            return ViewSample(self._ambient, self._projector, self._ids, self._depth2)
        if self._raw_coords is not None:
            return ViewSample(*self._to_raw(dx), self._ids, self._depth2)
        from scipy.ndimage import shift

        move = lambda a: shift(a, (0, 0, dx), order=1, mode="nearest").astype(np.float32)  # noqa: E731
        return ViewSample(move(self._ambient), move(self._projector), self._ids, self._depth2)

    def ground_truth(self, t_s: float, sample: ViewSample | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(left depth_m, left disparity) at ``t_s``; NaN where unknown or hidden in the right view."""
        dx = self._shift(t_s)
        if dx == 0.0:
            return self._depth.copy(), self._gt.copy()
        from scipy.ndimage import shift

        move = lambda a: shift(a, (0, dx), order=0, mode="constant", cval=np.nan).astype(np.float32)  # noqa: E731
        return move(self._depth), move(self._gt)


def stereo_pair_source(settings: SimulationSettings | None = None, *, left=None, right=None, disparity=None,
                       **kwargs) -> StereoPairSource:
    """A :class:`StereoPairSource`; without images, the bundled Middlebury motorcycle pair.

    Examples
    --------
    >>> from hybridstereo.sim import simulate_sequence
    >>> s = motorcycle_settings(duration_s=0.05)                     # doctest: +SKIP
    >>> r = simulate_sequence(s, source=stereo_pair_source(s))       # doctest: +SKIP
    """
    if settings is None:
        settings = motorcycle_settings()
    if left is None:
        import skimage.data

        left, right, disparity = skimage.data.stereo_motorcycle()
        kwargs.setdefault("name", "middlebury_motorcycle")
    elif right is None or disparity is None:
        raise SimulationError("stereo_pair_source: pass left, right and disparity together")
    return StereoPairSource(left, right, disparity, settings, **kwargs)
