"""Ray-cast renderer of the rig: both views' ambient and projector irradiance, depth and disparity."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._kernels import (OBJ_BOUND, OBJ_COLUMNS, OBJ_HF, OBJ_HMAX, OBJ_HMIN, OBJ_KIND, OBJ_POS, OBJ_R, OBJ_SIZE,
                       OBJ_TEX, OBJ_TEXSIZE, PARALLEL_MIN_PIXELS, TEX_LEVELS, cast_rays_kernel, cast_rays_kernel_serial,
                       shade_kernel, shade_kernel_serial)
from ._projector import DotPattern, shadow_map_intrinsics
from ._scene import Scene, rotation_matrix
from ._settings import ProjectorSettings, RigSettings

_TEX = 256


@dataclass(frozen=True, eq=False)
class ViewSample:
    """Both views at one instant.

    Attributes
    ----------
    ambient, projector : ndarray, shape (2, H, W), float32
        Irradiance from ambient light (× albedo) and from the projector at full power
        (× pattern × albedo × cosθ / r²), for the left (0) and right (1) camera.
    object_id : ndarray, shape (2, H, W), int32
        Index of the surface hit, -1 for none.
    depth_m : ndarray, shape (2, H, W), float32
        Depth along each camera's optical axis, NaN where nothing is hit.
    """

    ambient: np.ndarray
    projector: np.ndarray
    object_id: np.ndarray
    depth_m: np.ndarray


def disparity_from_depths(depth_left_m: np.ndarray, depth_right_m: np.ndarray, *, focal_px: float,
                          baseline_m: float, rel_tol: float = 0.02) -> np.ndarray:
    """Left-view disparity ``f·B/Z`` with NaN where the point is missing or hidden in the right view.

    A left pixel (x, y) at depth Z is visible on the right when ``x − d`` lies on the sensor and the
    right depth there (linearly interpolated between the two nearest columns, or at the nearest
    column) agrees with Z within ``rel_tol``.

    Parameters
    ----------
    depth_left_m, depth_right_m : ndarray, shape (H, W)
        Depths along the optical axis, NaN where nothing is hit.

    Returns
    -------
    disparity : ndarray, shape (H, W), float32
    """
    zl = np.asarray(depth_left_m, dtype=np.float64)
    zr = np.asarray(depth_right_m, dtype=np.float64)
    h, w = zl.shape
    with np.errstate(invalid="ignore", divide="ignore"):
        d = focal_px * baseline_m / zl
    xr = np.arange(w)[None, :] - d
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(d) & (xr >= -0.5) & (xr <= w - 0.5)
    xr = np.where(ok, xr, 0.0)
    x0 = np.clip(np.floor(xr), 0, w - 1).astype(np.int64)
    x1 = np.clip(x0 + 1, 0, w - 1)
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    z0 = zr[rows, x0]
    z1 = zr[rows, x1]
    with np.errstate(invalid="ignore"):
        frac = np.clip(xr - x0, 0, 1)
        zi = z0 * (1 - frac) + z1 * frac
        zn = np.where(frac < 0.5, z0, z1)
        close = lambda z: np.abs(z - zl) <= rel_tol * zl  # noqa: E731
        visible = ok & (close(zi) | close(zn))
    out = np.where(visible, d, np.nan).astype(np.float32)
    return out


class RaycastSource:
    """Renders a :class:`Scene` from the rig at any time (the simulator's view source).

    With a distorted rig (:attr:`RigSettings.is_distorted`) every raw pixel casts the ray of its
    undistorted direction (precomputed once per camera), so :meth:`sample` is in raw sensor
    coordinates, while :meth:`ground_truth` renders the undistorted pinhole (rectified) views.

    Parameters
    ----------
    scene : Scene
    rig : RigSettings
    projector : ProjectorSettings
    pattern : DotPattern
    """

    def __init__(self, scene: Scene, rig: RigSettings, projector: ProjectorSettings, pattern: DotPattern):
        from skimage.transform import resize

        self.scene = scene
        self.rig = rig
        self.projector = projector
        self.pattern = pattern
        objs = scene.objects
        k = len(objs)
        tex = []
        for o in objs:
            img = o.texture.image
            if img.shape != (_TEX, _TEX):
                img = resize(img, (_TEX, _TEX), order=1, anti_aliasing=False)
            tex.append(img.astype(np.float64))
        from scipy.ndimage import gaussian_filter

        base = np.stack(tex)
        levels = [base] + [np.stack([gaussian_filter(img, 0.5 * 2 ** lv, mode="wrap") for img in base])
                           for lv in range(1, TEX_LEVELS)]
        self._tex_atlas = np.ascontiguousarray(np.concatenate(levels))  # [level · n_textures + texture]
        hfs = [o.heights_m for o in objs if o.heights_m is not None]
        hshape = (max((h.shape[0] for h in hfs), default=2), max((h.shape[1] for h in hfs), default=2))
        atlas = np.zeros((max(len(hfs), 1),) + hshape)
        table = np.zeros((k, OBJ_COLUMNS))
        j = 0
        for i, o in enumerate(objs):
            sx, sy, sz = o.size_m
            table[i, OBJ_KIND] = o.kind_code
            table[i, OBJ_SIZE:OBJ_SIZE + 3] = o.size_m
            table[i, OBJ_HF] = 0
            if o.kind == "plane":
                bound = 0.5 * np.hypot(sx, sy)
            elif o.kind == "box":
                bound = 0.5 * np.sqrt(sx * sx + sy * sy + sz * sz)
            elif o.kind == "sphere":
                bound = sx
            else:
                h = o.heights_m
                atlas[j] = resize(h, hshape, order=1) if h.shape != hshape else h
                table[i, OBJ_HF] = j
                table[i, OBJ_HMIN] = atlas[j].min()
                table[i, OBJ_HMAX] = atlas[j].max()
                bound = np.sqrt(0.25 * (sx * sx + sy * sy) + np.abs(atlas[j]).max() ** 2)
                j += 1
            table[i, OBJ_BOUND] = bound * 1.0001 + 1e-6
            table[i, OBJ_TEX] = i
            table[i, OBJ_TEXSIZE:OBJ_TEXSIZE + 2] = o.texture.size_m
        self._table = table
        self._hf_atlas = atlas
        R_p = rotation_matrix(np.array([np.radians(projector.pitch_deg), np.radians(projector.yaw_deg), 0.0]))
        self._R_cp = R_p  # projector → left camera
        self._c_p_cam = np.asarray(projector.offset_m, dtype=np.float64)
        self._shadow_intr = shadow_map_intrinsics(projector, rig.focal_px)
        self.is_static = scene.is_static
        self.n_renders = 0
        from ._lens import pixel_rays

        pinhole = np.zeros((0, 0, 2))
        self._rays = [pixel_rays(rig.width, rig.height, rig.focal_px, rig.distortion(cam))
                      if any(rig.distortion(cam)) else pinhole for cam in (0, 1)]
        self._pinhole_rays = pinhole
        self._gt_cache = None  # static scene with a distorted rig: the rectified depths of the one pose

    # ------------------------------------------------------------------ geometry at time t
    def _object_arrays(self, t_s: float) -> np.ndarray:
        """The packed object table with the poses at ``t_s`` (R world → local)."""
        table = self._table.copy()
        for i, o in enumerate(self.scene.objects):
            R, p = o.pose(t_s)
            table[i, OBJ_R:OBJ_R + 9] = R.T.ravel()
            table[i, OBJ_POS:OBJ_POS + 3] = p
        return table

    def _cast(self, R_cw, c_w, fx, fy, cx, cy, width, height, table, rays=None):
        z = np.empty((height, width))
        X = np.empty((height, width, 3))
        n = np.empty((height, width, 3))
        alb = np.empty((height, width))
        oid = np.empty((height, width), dtype=np.int64)
        kernel = cast_rays_kernel if width * height >= PARALLEL_MIN_PIXELS else cast_rays_kernel_serial
        kernel(np.ascontiguousarray(R_cw), np.ascontiguousarray(c_w, dtype=np.float64), float(fx), float(fy),
               float(cx), float(cy), self._pinhole_rays if rays is None else rays, table, self._hf_atlas,
               self._tex_atlas, z, X, n, alb, oid)
        return z, X, n, alb, oid

    def sample(self, t_s: float) -> ViewSample:
        """Render both views at ``t_s``."""
        self.n_renders += 1
        rig = self.rig
        arrays = self._object_arrays(t_s)
        R_wc, c_w = self.scene.rig_pose(t_s)
        R_wp = R_wc @ self._R_cp
        c_p = c_w + R_wc @ self._c_p_cam
        power = self.projector.power if self.projector.enabled else 0.0
        sw, sh, sfx, sfy, scx, scy = self._shadow_intr
        if power > 0:
            shadow, *_ = self._cast(R_wp, c_p, sfx, sfy, scx, scy, sw, sh, arrays)
        else:
            shadow = np.zeros((2, 2))
        h, w = rig.height, rig.width
        amb = np.empty((2, h, w), dtype=np.float32)
        proj = np.empty((2, h, w), dtype=np.float32)
        oids = np.empty((2, h, w), dtype=np.int32)
        depth = np.empty((2, h, w), dtype=np.float32)
        pat = self.pattern
        for cam in range(2):
            c_cam = c_w + R_wc @ np.array([cam * rig.baseline_m, 0.0, 0.0])
            z, X, n, alb, oid = self._cast(R_wc, c_cam, rig.focal_px, rig.focal_px, rig.cx, rig.cy, w, h, arrays,
                                           self._rays[cam])
            A = np.empty((h, w))
            Pr = np.empty((h, w))
            shade = shade_kernel if w * h >= PARALLEL_MIN_PIXELS else shade_kernel_serial
            shade(X, n, alb, oid, float(self.scene.ambient), float(self.scene.background_albedo),
                         np.ascontiguousarray(R_wp.T), c_p, pat.image, pat.fx, pat.fy, pat.cx, pat.cy,
                         shadow, sfx, sfy, scx, scy, float(power), A, Pr)
            amb[cam] = A
            proj[cam] = Pr
            oids[cam] = oid
            depth[cam] = np.where(oid >= 0, z, np.nan)
        return ViewSample(amb, proj, oids, depth)

    def _rectified_depths(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Depths of the undistorted pinhole (rectified) left and right views at ``t_s``, NaN where nothing is hit."""
        rig = self.rig
        arrays = self._object_arrays(t_s)
        R_wc, c_w = self.scene.rig_pose(t_s)
        out = []
        for cam in range(2):
            c_cam = c_w + R_wc @ np.array([cam * rig.baseline_m, 0.0, 0.0])
            z, _, _, _, oid = self._cast(R_wc, c_cam, rig.focal_px, rig.focal_px, rig.cx, rig.cy, rig.width,
                                         rig.height, arrays)
            out.append(np.where(oid >= 0, z, np.nan).astype(np.float32))
        return out[0], out[1]

    def ground_truth(self, t_s: float, sample: ViewSample | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(left depth_m, left disparity) at ``t_s``, each float32 [H, W] with NaN invalid.

        Always in the rectified frame (the undistorted pinhole cameras); with a distorted rig
        this casts its own rays and ``sample`` (raw coordinates) is not used.
        """
        if self.rig.is_distorted:
            if self.is_static and self._gt_cache is not None:
                zl, zr = self._gt_cache
            else:
                zl, zr = self._rectified_depths(t_s)
                if self.is_static:
                    self._gt_cache = (zl, zr)
        else:
            s = sample if sample is not None else self.sample(t_s)
            zl, zr = s.depth_m[0], s.depth_m[1]
        d = disparity_from_depths(zl, zr, focal_px=self.rig.focal_px, baseline_m=self.rig.baseline_m)
        return zl.copy(), d
