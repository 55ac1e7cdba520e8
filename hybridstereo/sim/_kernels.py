"""Numba kernels of the simulator: ray casting, projector shading, the event pixel and the arbiter.

Each kernel has a plain reference that the tests compare against: the ray caster and
the shader against their own ``.py_func`` (pure Python, same code) and against analytic
scenes; :func:`event_block_kernel` against the vectorised NumPy
:func:`hybridstereo.sim._camera.event_block_reference`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_INF = np.inf
_TMIN = 1e-6
#: Below this many pixels the single-threaded twins run: starting threads costs more than it saves.
PARALLEL_MIN_PIXELS = 20_000


#: Columns of the packed object table (one row an object, float64).
OBJ_KIND, OBJ_R, OBJ_POS, OBJ_SIZE, OBJ_BOUND, OBJ_HF, OBJ_HMIN, OBJ_HMAX, OBJ_TEX, OBJ_TEXSIZE = (
    0, 1, 10, 13, 16, 17, 18, 19, 20, 21)
OBJ_COLUMNS = 23
#: Pre-filtered texture levels: level l is blurred by σ = 2^l / 2 texels (level 0 sharp).
TEX_LEVELS = 7


@nb.njit(cache=True, error_model="numpy", inline="always")
def _bilinear_wrap(atlas, ti, u, v):
    """Bilinear lookup in ``atlas[ti]`` at (column u, row v), repeating the image."""
    h = atlas.shape[1]
    w = atlas.shape[2]
    x = u - math.floor(u / w) * w
    y = v - math.floor(v / h) * h
    x0 = int(x)
    y0 = int(y)
    fx = x - x0
    fy = y - y0
    if x0 >= w:
        x0 = w - 1
    if y0 >= h:
        y0 = h - 1
    x1 = x0 + 1 if x0 + 1 < w else 0
    y1 = y0 + 1 if y0 + 1 < h else 0
    return ((atlas[ti, y0, x0] * (1 - fx) + atlas[ti, y0, x1] * fx) * (1 - fy)
            + (atlas[ti, y1, x0] * (1 - fx) + atlas[ti, y1, x1] * fx) * fy)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _bilinear_clamp(img, x, y):
    h, w = img.shape
    if x < 0.0:
        x = 0.0
    if y < 0.0:
        y = 0.0
    if x > w - 1.0:
        x = w - 1.0
    if y > h - 1.0:
        y = h - 1.0
    x0 = min(int(x), w - 2)
    y0 = min(int(y), h - 2)
    fx = x - x0
    fy = y - y0
    return ((img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy)
            + (img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx) * fy)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _hf_height(hf_atlas, hi, sx, sy, x, y):
    h = hf_atlas.shape[1]
    w = hf_atlas.shape[2]
    fx = min(max((x / sx + 0.5) * (w - 1), 0.0), w - 1.0)
    fy = min(max((y / sy + 0.5) * (h - 1), 0.0), h - 1.0)
    x0 = min(int(fx), w - 2)
    y0 = min(int(fy), h - 2)
    ax = fx - x0
    ay = fy - y0
    return ((hf_atlas[hi, y0, x0] * (1 - ax) + hf_atlas[hi, y0, x0 + 1] * ax) * (1 - ay)
            + (hf_atlas[hi, y0 + 1, x0] * (1 - ax) + hf_atlas[hi, y0 + 1, x0 + 1] * ax) * ay)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _hit_plane(sx, sy, ox, oy, oz, dx, dy, dz, tbest):
    """Rectangle ``sx × sy`` in local z = 0: (t, nx, ny, nz, u, v); t = inf when missed."""
    if abs(dz) < 1e-12:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    t = -oz / dz
    x = ox + t * dx
    y = oy + t * dy
    if t <= _TMIN or t >= tbest or abs(x) > 0.5 * sx or abs(y) > 0.5 * sy:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    return t, 0.0, 0.0, 1.0, x + 0.5 * sx, y + 0.5 * sy


@nb.njit(cache=True, error_model="numpy", inline="always")
def _hit_sphere(r, ox, oy, oz, dx, dy, dz, tbest):
    """Sphere of radius r at the origin (unit direction)."""
    b = ox * dx + oy * dy + oz * dz
    c = ox * ox + oy * oy + oz * oz - r * r
    disc = b * b - c
    if disc < 0:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    sq = math.sqrt(disc)
    t = -b - sq
    if t <= _TMIN:
        t = -b + sq
    if t <= _TMIN or t >= tbest:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    x = (ox + t * dx) / r
    y = (oy + t * dy) / r
    z = (oz + t * dz) / r
    return t, x, y, z, math.atan2(x, z) * r, math.asin(max(-1.0, min(1.0, y))) * r


@nb.njit(cache=True, error_model="numpy", inline="always")
def _slab(lx, ly, zlo, zhi, ox, oy, oz, dx, dy, dz):
    """Ray against the box [-lx, lx] × [-ly, ly] × [zlo, zhi]: (tnear, tfar, axis of tnear)."""
    tnear = -_INF
    tfar = _INF
    axis = 0
    if abs(dx) < 1e-15:
        if ox < -lx or ox > lx:
            return _INF, -_INF, 0
    else:
        t1 = (-lx - ox) / dx
        t2 = (lx - ox) / dx
        tnear = min(t1, t2)
        tfar = max(t1, t2)
    if abs(dy) < 1e-15:
        if oy < -ly or oy > ly:
            return _INF, -_INF, 0
    else:
        t1 = (-ly - oy) / dy
        t2 = (ly - oy) / dy
        if min(t1, t2) > tnear:
            tnear = min(t1, t2)
            axis = 1
        tfar = min(tfar, max(t1, t2))
    if abs(dz) < 1e-15:
        if oz < zlo or oz > zhi:
            return _INF, -_INF, 0
    else:
        t1 = (zlo - oz) / dz
        t2 = (zhi - oz) / dz
        if min(t1, t2) > tnear:
            tnear = min(t1, t2)
            axis = 2
        tfar = min(tfar, max(t1, t2))
    return tnear, tfar, axis


@nb.njit(cache=True, error_model="numpy", inline="always")
def _hit_box(sx, sy, sz, ox, oy, oz, dx, dy, dz, tbest):
    """Box with edge lengths (sx, sy, sz) centred at the origin."""
    lx, ly, lz = 0.5 * sx, 0.5 * sy, 0.5 * sz
    tnear, tfar, axis = _slab(lx, ly, -lz, lz, ox, oy, oz, dx, dy, dz)
    if tnear > tfar or tfar <= _TMIN:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    t = tnear if tnear > _TMIN else tfar
    if t >= tbest:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    px = ox + t * dx
    py = oy + t * dy
    pz = oz + t * dz
    if axis == 0:
        return t, (-1.0 if dx > 0 else 1.0), 0.0, 0.0, py + ly, pz + lz
    if axis == 1:
        return t, 0.0, (-1.0 if dy > 0 else 1.0), 0.0, pz + lz, px + lx
    return t, 0.0, 0.0, (-1.0 if dz > 0 else 1.0), px + lx, py + ly


@nb.njit(cache=True, error_model="numpy", inline="always")
def _hit_heightfield(sx, sy, hmin, hmax, hf_atlas, hi, ox, oy, oz, dx, dy, dz, tbest):
    """Local z = h(x, y) over sx × sy: march the bounding slab, bisect the first sign change."""
    tnear, tfar, axis = _slab(0.5 * sx, 0.5 * sy, hmin - 1e-4, hmax + 1e-4, ox, oy, oz, dx, dy, dz)
    ta = max(tnear, _TMIN)
    tb = min(tfar, tbest)
    if tnear > tfar or ta >= tb:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    # march about one step per heightfield cell crossed (a ray meeting the relief head-on crosses few)
    cells = math.sqrt(dx * dx + dy * dy) * (tb - ta) / min(sx / (hf_atlas.shape[2] - 1), sy / (hf_atlas.shape[1] - 1))
    n_steps = min(16, max(3, int(cells) + 2))
    prev_t = ta
    prev_f = oz + ta * dz - _hf_height(hf_atlas, hi, sx, sy, ox + ta * dx, oy + ta * dy)
    hit = -1.0
    for k in range(1, n_steps + 1):
        t = ta + (tb - ta) * k / n_steps
        f = oz + t * dz - _hf_height(hf_atlas, hi, sx, sy, ox + t * dx, oy + t * dy)
        if (f <= 0.0) != (prev_f <= 0.0):
            lo_t = prev_t
            hi_t = t
            f_lo = prev_f
            for _ in range(10):
                mid = 0.5 * (lo_t + hi_t)
                fm = oz + mid * dz - _hf_height(hf_atlas, hi, sx, sy, ox + mid * dx, oy + mid * dy)
                if (fm <= 0.0) == (f_lo <= 0.0):
                    lo_t = mid
                    f_lo = fm
                else:
                    hi_t = mid
            hit = 0.5 * (lo_t + hi_t)
            break
        prev_t = t
        prev_f = f
    if hit < 0.0:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    x = ox + hit * dx
    y = oy + hit * dy
    e = 1e-3 * max(sx, sy)
    gx = (_hf_height(hf_atlas, hi, sx, sy, x + e, y) - _hf_height(hf_atlas, hi, sx, sy, x - e, y)) / (2 * e)
    gy = (_hf_height(hf_atlas, hi, sx, sy, x, y + e) - _hf_height(hf_atlas, hi, sx, sy, x, y - e)) / (2 * e)
    nn = math.sqrt(gx * gx + gy * gy + 1.0)
    return hit, -gx / nn, -gy / nn, 1.0 / nn, x + 0.5 * sx, y + 0.5 * sy


@nb.njit(cache=True, error_model="numpy", inline="always")
def _local_ray(obj, k, px, py, pz, dwx, dwy, dwz):
    """Ray origin offset (px, py, pz) and direction in object k's local frame."""
    r0 = obj[k, OBJ_R]
    r1 = obj[k, OBJ_R + 1]
    r2 = obj[k, OBJ_R + 2]
    r3 = obj[k, OBJ_R + 3]
    r4 = obj[k, OBJ_R + 4]
    r5 = obj[k, OBJ_R + 5]
    r6 = obj[k, OBJ_R + 6]
    r7 = obj[k, OBJ_R + 7]
    r8 = obj[k, OBJ_R + 8]
    return (r0 * px + r1 * py + r2 * pz, r3 * px + r4 * py + r5 * pz, r6 * px + r7 * py + r8 * pz,
            r0 * dwx + r1 * dwy + r2 * dwz, r3 * dwx + r4 * dwy + r5 * dwz, r6 * dwx + r7 * dwy + r8 * dwz)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _culled(obj, k, px, py, pz, dwx, dwy, dwz, best_t):
    """True when the ray misses object k's bounding sphere or meets it beyond ``best_t``."""
    bnd = obj[k, OBJ_BOUND]
    bproj = -(px * dwx + py * dwy + pz * dwz)
    c2 = px * px + py * py + pz * pz - bproj * bproj
    if c2 > bnd * bnd:
        return True
    half = math.sqrt(bnd * bnd - c2)
    return bproj + half <= _TMIN or bproj - half >= best_t


@nb.njit(cache=True, error_model="numpy", inline="always")
def _to_world(obj, k, nx, ny, nz):
    """Local normal → world normal (R_wlᵀ n)."""
    return (obj[k, OBJ_R] * nx + obj[k, OBJ_R + 3] * ny + obj[k, OBJ_R + 6] * nz,
            obj[k, OBJ_R + 1] * nx + obj[k, OBJ_R + 4] * ny + obj[k, OBJ_R + 7] * nz,
            obj[k, OBJ_R + 2] * nx + obj[k, OBJ_R + 5] * ny + obj[k, OBJ_R + 8] * nz)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _write_hit(yy, xx, obj, tex_atlas, fx, t, uz, cx_w, cy_w, cz_w, dwx, dwy, dwz, k, nx, ny, nz, u, v,
               out_z, out_X, out_n, out_albedo, out_id):
    wx, wy, wz = _to_world(obj, k, nx, ny, nz)
    ts = tex_atlas.shape[1]
    # pixel footprint on the surface in texels picks the pre-filtered level (no texture aliasing)
    cos = max(abs(wx * dwx + wy * dwy + wz * dwz), 0.25)
    texels = t / (fx * cos) * ts / min(obj[k, OBJ_TEXSIZE], obj[k, OBJ_TEXSIZE + 1])
    level = 0
    if texels > 1.0:
        level = min(int(math.log2(texels) + 0.5), TEX_LEVELS - 1)
    ti = level * (tex_atlas.shape[0] // TEX_LEVELS) + int(obj[k, OBJ_TEX])
    out_id[yy, xx] = k
    out_albedo[yy, xx] = _bilinear_wrap(tex_atlas, ti, u / obj[k, OBJ_TEXSIZE] * ts, v / obj[k, OBJ_TEXSIZE + 1] * ts)
    out_z[yy, xx] = t * uz
    out_X[yy, xx, 0] = cx_w + t * dwx
    out_X[yy, xx, 1] = cy_w + t * dwy
    out_X[yy, xx, 2] = cz_w + t * dwz
    out_n[yy, xx, 0] = wx
    out_n[yy, xx, 1] = wy
    out_n[yy, xx, 2] = wz


@nb.njit(cache=True, error_model="numpy", inline="always")
def _cast_row(yy, R_cw, c_w, fx, fy, cx, cy, rays, obj, hf_atlas, tex_atlas, out_z, out_X, out_n, out_albedo,
              out_id):
    """One image row: analytic primitives first, then heightfields limited by the nearest hit so far.

    ``rays`` (H, W, 2) holds each pixel's normalised direction (X/Z, Y/Z) (a distorted lens);
    an empty (0, 0, 2) array means the pinhole ``((x − cx)/fx, (y − cy)/fy)``.
    """
    w = out_z.shape[1]
    use_rays = rays.shape[0] > 0
    cx_w = c_w[0]
    cy_w = c_w[1]
    cz_w = c_w[2]
    n_obj = obj.shape[0]
    has_hf = False
    for k in range(n_obj):
        if obj[k, OBJ_KIND] == 3.0:
            has_hf = True
    for xx in range(w):
        if use_rays:
            ux = rays[yy, xx, 0]
            uy = rays[yy, xx, 1]
        else:
            ux = (xx - cx) / fx
            uy = (yy - cy) / fy
        nrm = math.sqrt(ux * ux + uy * uy + 1.0)
        ux /= nrm
        uy /= nrm
        uz = 1.0 / nrm
        dwx = R_cw[0, 0] * ux + R_cw[0, 1] * uy + R_cw[0, 2] * uz
        dwy = R_cw[1, 0] * ux + R_cw[1, 1] * uy + R_cw[1, 2] * uz
        dwz = R_cw[2, 0] * ux + R_cw[2, 1] * uy + R_cw[2, 2] * uz
        best_t = _INF
        best_k = -1
        bnx = 0.0
        bny = 0.0
        bnz = 1.0
        bu = 0.0
        bv = 0.0
        for k in range(n_obj):
            kind = obj[k, OBJ_KIND]
            if kind == 3.0:
                continue
            px = cx_w - obj[k, OBJ_POS]
            py = cy_w - obj[k, OBJ_POS + 1]
            pz = cz_w - obj[k, OBJ_POS + 2]
            if _culled(obj, k, px, py, pz, dwx, dwy, dwz, best_t):
                continue
            ox, oy, oz, dx, dy, dz = _local_ray(obj, k, px, py, pz, dwx, dwy, dwz)
            sx = obj[k, OBJ_SIZE]
            sy = obj[k, OBJ_SIZE + 1]
            if kind == 0.0:
                t, nx, ny, nz, u, v = _hit_plane(sx, sy, ox, oy, oz, dx, dy, dz, best_t)
            elif kind == 1.0:
                t, nx, ny, nz, u, v = _hit_box(sx, sy, obj[k, OBJ_SIZE + 2], ox, oy, oz, dx, dy, dz, best_t)
            else:
                t, nx, ny, nz, u, v = _hit_sphere(sx, ox, oy, oz, dx, dy, dz, best_t)
            if t < best_t:
                best_t, best_k, bnx, bny, bnz, bu, bv = t, k, nx, ny, nz, u, v
        if has_hf:
            for k in range(n_obj):
                if obj[k, OBJ_KIND] != 3.0:
                    continue
                px = cx_w - obj[k, OBJ_POS]
                py = cy_w - obj[k, OBJ_POS + 1]
                pz = cz_w - obj[k, OBJ_POS + 2]
                if _culled(obj, k, px, py, pz, dwx, dwy, dwz, best_t):
                    continue
                ox, oy, oz, dx, dy, dz = _local_ray(obj, k, px, py, pz, dwx, dwy, dwz)
                t, nx, ny, nz, u, v = _hit_heightfield(obj[k, OBJ_SIZE], obj[k, OBJ_SIZE + 1], obj[k, OBJ_HMIN],
                                                       obj[k, OBJ_HMAX], hf_atlas, int(obj[k, OBJ_HF]), ox, oy, oz,
                                                       dx, dy, dz, best_t)
                if t < best_t:
                    best_t, best_k, bnx, bny, bnz, bu, bv = t, k, nx, ny, nz, u, v
        if best_k < 0:
            out_id[yy, xx] = -1
            out_albedo[yy, xx] = 0.0
            out_z[yy, xx] = _INF
            for c in range(3):
                out_X[yy, xx, c] = 0.0
                out_n[yy, xx, c] = 0.0
            out_n[yy, xx, 2] = 1.0
        else:
            _write_hit(yy, xx, obj, tex_atlas, fx, best_t, uz, cx_w, cy_w, cz_w, dwx, dwy, dwz, best_k, bnx, bny, bnz,
                       bu, bv, out_z, out_X, out_n, out_albedo, out_id)


@nb.njit(cache=True, error_model="numpy", parallel=True)
def cast_rays_kernel(R_cw, c_w, fx, fy, cx, cy, rays, obj, hf_atlas, tex_atlas, out_z, out_X, out_n, out_albedo,
                     out_id):
    """Cast one ray a pixel of a pinhole camera (pose R_cw: camera → world, centre c_w).

    ``rays`` is an empty (0, 0, 2) float64 array for the pinhole, or each pixel's normalised
    undistorted direction (X/Z, Y/Z), shape (H, W, 2), for a distorted lens. ``obj`` is the
    packed object table (columns ``OBJ_*``; R is world → local). Fills ``out_z`` (depth along
    the optical axis, inf when nothing is hit), ``out_X`` / ``out_n`` (world hit point and unit
    normal, [H, W, 3]), ``out_albedo`` and ``out_id`` (object index, -1).
    """
    for yy in nb.prange(out_z.shape[0]):
        _cast_row(yy, R_cw, c_w, fx, fy, cx, cy, rays, obj, hf_atlas, tex_atlas, out_z, out_X, out_n, out_albedo,
                  out_id)


@nb.njit(cache=True, error_model="numpy")
def cast_rays_kernel_serial(R_cw, c_w, fx, fy, cx, cy, rays, obj, hf_atlas, tex_atlas, out_z, out_X, out_n,
                            out_albedo, out_id):
    """Single-threaded twin of :func:`cast_rays_kernel` (no thread start-up: for small inputs)."""
    for yy in range(out_z.shape[0]):
        _cast_row(yy, R_cw, c_w, fx, fy, cx, cy, rays, obj, hf_atlas, tex_atlas, out_z, out_X, out_n, out_albedo,
                  out_id)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _shade_row(yy, X, n, albedo, oid, ambient, background_albedo, R_pw, c_p, pattern, pfx, pfy, pcx, pcy, shadow, sfx,
               sfy, scx, scy, power, out_A, out_P):
    h, w = oid.shape
    sh, sw = shadow.shape
    for xx in range(w):
        if oid[yy, xx] < 0:
            out_A[yy, xx] = ambient * background_albedo
            out_P[yy, xx] = 0.0
            continue
        a = albedo[yy, xx]
        out_A[yy, xx] = ambient * a
        qx = X[yy, xx, 0] - c_p[0]
        qy = X[yy, xx, 1] - c_p[1]
        qz = X[yy, xx, 2] - c_p[2]
        px = R_pw[0, 0] * qx + R_pw[0, 1] * qy + R_pw[0, 2] * qz
        py = R_pw[1, 0] * qx + R_pw[1, 1] * qy + R_pw[1, 2] * qz
        pz = R_pw[2, 0] * qx + R_pw[2, 1] * qy + R_pw[2, 2] * qz
        value = 0.0
        if pz > 1e-6:
            sx = sfx * px / pz + scx
            sy = sfy * py / pz + scy
            if -0.5 <= sx <= sw - 0.5 and -0.5 <= sy <= sh - 0.5:
                # lit unless every neighbouring shadow-map texel holds a clearly nearer surface
                x0 = min(max(int(math.floor(sx)), 0), sw - 1)
                y0 = min(max(int(math.floor(sy)), 0), sh - 1)
                x1 = min(x0 + 1, sw - 1)
                y1 = min(y0 + 1, sh - 1)
                zmax = max(max(shadow[y0, x0], shadow[y0, x1]), max(shadow[y1, x0], shadow[y1, x1]))
                if pz <= zmax * 1.01 + 2e-3:
                    u = pfx * px / pz + pcx
                    v = pfy * py / pz + pcy
                    ph, pw_ = pattern.shape
                    if -0.5 <= u <= pw_ - 0.5 and -0.5 <= v <= ph - 0.5:
                        r2 = qx * qx + qy * qy + qz * qz
                        r = math.sqrt(r2)
                        cos = abs(n[yy, xx, 0] * qx + n[yy, xx, 1] * qy + n[yy, xx, 2] * qz) / r
                        value = power * _bilinear_clamp(pattern, u, v) * a * cos / r2
        out_P[yy, xx] = value


# ------------------------------------------------------------------------------------------- event pixel


@nb.njit(cache=True, error_model="numpy", parallel=True)
def shade_kernel(X, n, albedo, oid, ambient, background_albedo, R_pw, c_p, pattern, pfx, pfy, pcx, pcy,
                 shadow, sfx, sfy, scx, scy, power, out_A, out_P):
    """Ambient and projector irradiance of each camera pixel (DESIGN §5).

    ``out_A = ambient·albedo``; ``out_P = power·pattern(u, v)·albedo·cosθ / r²`` where the
    projector sees the point (not outside its field of view, not behind a nearer surface of
    ``shadow``: projector-frame depth map). Pixels with no hit get background albedo and P = 0.
    """
    for yy in nb.prange(oid.shape[0]):
        _shade_row(yy, X, n, albedo, oid, ambient, background_albedo, R_pw, c_p, pattern, pfx, pfy, pcx, pcy, shadow,
                   sfx, sfy, scx, scy, power, out_A, out_P)


@nb.njit(cache=True, error_model="numpy")
def shade_kernel_serial(X, n, albedo, oid, ambient, background_albedo, R_pw, c_p, pattern, pfx, pfy, pcx, pcy,
                 shadow, sfx, sfy, scx, scy, power, out_A, out_P):
    """Single-threaded twin of :func:`shade_kernel` (no thread start-up: for small inputs)."""
    for yy in range(oid.shape[0]):
        _shade_row(yy, X, n, albedo, oid, ambient, background_albedo, R_pw, c_p, pattern, pfx, pfy, pcx, pcy, shadow,
                   sfx, sfy, scx, scy, power, out_A, out_P)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _lf(s, la, b, tau, k):
    if tau > 0.0:
        return la + b * (s - tau) + k * math.exp(-s / tau)
    return la + b * s


@nb.njit(cache=True, error_model="numpy")
def _crossing(level, dt, la, b, tau, k, lf0, lf_end, drift):
    """Time s in [0, dt] at which lf(s) + drift·s reaches ``level`` (bracketed Newton)."""
    g0 = (lf0 if tau > 0.0 else la) - level
    g1 = lf_end + drift * dt - level
    if tau <= 0.0 and (lf0 - level) * (la - level) <= 0.0:
        return 0.0  # crossed by the jump at the start of the step
    if g0 == 0.0 or (g0 > 0.0) == (g1 > 0.0):
        return 0.0 if abs(g0) <= abs(g1) else dt
    if tau <= 0.0 and b + drift != 0.0:
        s = (level - la) / (b + drift)
        return min(max(s, 0.0), dt)
    rising = g1 > 0.0
    lo = 0.0
    hi = dt
    s = dt * g0 / (g0 - g1)
    if tau > 0.0:
        # start from the exact answer without ramp and drift: lf relaxing from lf0 to la
        ratio = (lf0 - la) / (level - la) if level != la else 0.0
        if ratio > 1.0:
            s_exp = tau * math.log(ratio)
            if b == 0.0 and drift == 0.0:
                return min(s_exp, dt)
            if s_exp < dt:
                s = s_exp
    for _ in range(30):
        g = _lf(s, la, b, tau, k) + drift * s - level
        if (g > 0.0) == rising:
            hi = s
        else:
            lo = s
        if tau > 0.0:
            dg = b - k / tau * math.exp(-s / tau) + drift
        else:
            dg = b + drift
        s_new = s - g / dg if dg != 0.0 else 0.5 * (lo + hi)
        if not lo < s_new < hi:
            s_new = 0.5 * (lo + hi)
        if abs(s_new - s) < 1e-10:  # 0.1 ns: timestamps are whole µs
            s = s_new
            break
        s = s_new
    return s


@nb.njit(cache=True, error_model="numpy", inline="always")
def _event_range(r, A, P, g_idx, fa, fb, ma, mb, aa, ab, ta, tb, lf, ref, last_t, c_on, c_off, log_eps, use_pr, bw_hz,
                 bw_half, refractory_s, leak_hz, n_ranges, cap, out_t, out_i, out_p, counts):
    n_pix = lf.shape[0]
    n_steps = ta.shape[0]
    per = (n_pix + n_ranges - 1) // n_ranges
    i0 = r * per
    i1 = min(n_pix, i0 + per)
    base = r * cap
    c = 0
    overflow = False
    for i in range(i0, i1):
        if overflow:
            break
        l_state = lf[i]
        rf = ref[i]
        lt = last_t[i]
        con = c_on[i]
        coff = c_off[i]
        drift = leak_hz * con
        for j in range(n_steps):
            g = g_idx[j]
            a0 = np.float64(A[g, i])
            a1 = np.float64(A[g + 1, i])
            p0 = np.float64(P[g, i])
            p1 = np.float64(P[g + 1, i])
            ia = (a0 + (a1 - a0) * fa[j]) * aa[j] + (p0 + (p1 - p0) * fa[j]) * ma[j]
            ib = (a0 + (a1 - a0) * fb[j]) * ab[j] + (p0 + (p1 - p0) * fb[j]) * mb[j]
            la = math.log(ia + log_eps)
            lb = math.log(ib + log_eps)
            dt = tb[j] - ta[j]
            b = (lb - la) / dt
            tau = 0.0
            if use_pr:
                im = 0.5 * (ia + ib)
                tau = 1.0 / (2.0 * math.pi * bw_hz * im / (im + bw_half))
            if tau > 0.0:
                kk = l_state - la + b * tau
                lf_end = la + b * (dt - tau) + kk * math.exp(-dt / tau)
            else:
                kk = 0.0
                lf_end = lb
            d_end = lf_end - (rf - drift * dt)
            n_ev = 0
            pol = 1
            step_c = con
            if d_end >= con:
                n_ev = int(math.floor(d_end / con))
            elif d_end <= -coff:
                n_ev = int(math.floor(-d_end / coff))
                pol = 0
                step_c = -coff
            if n_ev > 64:
                n_ev = 64
            for e in range(1, n_ev + 1):
                level = rf + e * step_c
                s = _crossing(level, dt, la, b, tau, kk, l_state, lf_end, drift)
                t_ev = ta[j] + s
                if t_ev >= lt + refractory_s:
                    if c >= cap:
                        overflow = True
                        break
                    out_t[base + c] = t_ev
                    out_i[base + c] = i
                    out_p[base + c] = pol
                    c += 1
                    lt = t_ev
            if overflow:
                break
            rf = rf - drift * dt + n_ev * step_c
            l_state = lf_end
        lf[i] = l_state
        ref[i] = rf
        last_t[i] = lt
    counts[r] = cap + 1 if overflow else c


@nb.njit(cache=True, error_model="numpy", parallel=True)
def event_block_kernel(A, P, g_idx, fa, fb, ma, mb, aa, ab, ta, tb, lf, ref, last_t, c_on, c_off,
                       log_eps, use_pr, bw_hz, bw_half, refractory_s, leak_hz, n_ranges, cap,
                       out_t, out_i, out_p, counts):
    """Advance every pixel through the steps of one block, writing its events.

    Parameters
    ----------
    A, P : ndarray, shape (S, N), float32
        Ambient and projector irradiance at the block's S geometry samples.
    g_idx, fa, fb : ndarray, shape (J,)
        Per step: geometry interval and interpolation fractions at its start / end.
    ma, mb, aa, ab : ndarray, shape (J,)
        Projector modulation and ambient factor at the step's start (just after) and end (just before).
    ta, tb : ndarray, shape (J,), float64
        Step start / end (s).
    lf, ref, last_t : ndarray, shape (N,), float64
        Filtered log intensity, memorised level and last event time (updated in place).
    c_on, c_off : ndarray, shape (N,), float64
        Per-pixel thresholds.
    n_ranges, cap : int
        Pixels are split into ``n_ranges`` contiguous ranges, each writing at most ``cap`` events
        into its slice ``[r·cap, (r+1)·cap)`` of ``out_t``, ``out_i``, ``out_p``.
    counts : ndarray, shape (n_ranges,), int64
        Events written per range; a range that overflows stops and reports ``cap + 1``.
    """
    for r in nb.prange(n_ranges):
        _event_range(r, A, P, g_idx, fa, fb, ma, mb, aa, ab, ta, tb, lf, ref, last_t, c_on, c_off, log_eps, use_pr,
                     bw_hz, bw_half, refractory_s, leak_hz, n_ranges, cap, out_t, out_i, out_p, counts)


@nb.njit(cache=True, error_model="numpy")
def event_block_kernel_serial(A, P, g_idx, fa, fb, ma, mb, aa, ab, ta, tb, lf, ref, last_t, c_on, c_off,
                       log_eps, use_pr, bw_hz, bw_half, refractory_s, leak_hz, n_ranges, cap,
                       out_t, out_i, out_p, counts):
    """Single-threaded twin of :func:`event_block_kernel` (no thread start-up: for small inputs)."""
    for r in range(n_ranges):
        _event_range(r, A, P, g_idx, fa, fb, ma, mb, aa, ab, ta, tb, lf, ref, last_t, c_on, c_off, log_eps, use_pr,
                     bw_hz, bw_half, refractory_s, leak_hz, n_ranges, cap, out_t, out_i, out_p, counts)


@nb.njit(cache=True, error_model="numpy")
def readout_kernel(t_in, period_s, max_delay_s, last_out, out_t, keep):
    """Serve time-sorted events through an arbiter of fixed throughput (one event per ``period_s``).

    An event leaves at ``max(t, previous departure + period_s)``; one that would wait more than
    ``max_delay_s`` is dropped. Returns (new last departure, dropped count, delayed count, max delay).
    """
    dropped = 0
    delayed = 0
    max_delay = 0.0
    for k in range(t_in.shape[0]):
        t = t_in[k]
        depart = max(t, last_out + period_s)
        delay = depart - t
        if delay > max_delay_s:
            keep[k] = False
            dropped += 1
            continue
        keep[k] = True
        if delay > 0.0:
            delayed += 1
            if delay > max_delay:
                max_delay = delay
        out_t[k] = depart
        last_out = depart
    return last_out, dropped, delayed, max_delay
