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


@nb.njit(cache=True, inline="always")
def _bilinear_wrap(img, u, v):
    h, w = img.shape
    x = u - math.floor(u / w) * w
    y = v - math.floor(v / h) * h
    x0 = int(x)
    y0 = int(y)
    fx = x - x0
    fy = y - y0
    x0 = x0 % w
    y0 = y0 % h
    x1 = (x0 + 1) % w
    y1 = (y0 + 1) % h
    return ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy)
            + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)


@nb.njit(cache=True, inline="always")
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


@nb.njit(cache=True)
def _hf_height(hf, sx, sy, x, y):
    h, w = hf.shape
    return _bilinear_clamp(hf, (x / sx + 0.5) * (w - 1), (y / sy + 0.5) * (h - 1))


@nb.njit(cache=True)
def _intersect(kind, size, hf, hmin, hmax, ox, oy, oz, dx, dy, dz, tbest):
    """Nearest hit in the object's local frame: (t, nx, ny, nz, u, v) with t = inf if none."""
    if kind == 0:  # rectangle in local z = 0
        if abs(dz) < 1e-12:
            return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
        t = -oz / dz
        if t <= _TMIN or t >= tbest:
            return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
        x = ox + t * dx
        y = oy + t * dy
        if abs(x) > 0.5 * size[0] or abs(y) > 0.5 * size[1]:
            return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
        return t, 0.0, 0.0, 1.0, x + 0.5 * size[0], y + 0.5 * size[1]
    if kind == 2:  # sphere of radius size[0]
        r = size[0]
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
    # box (kind 1) or the bounding slab of a heightfield (kind 3)
    if kind == 1:
        lo0, lo1, lo2 = -0.5 * size[0], -0.5 * size[1], -0.5 * size[2]
        hi0, hi1, hi2 = 0.5 * size[0], 0.5 * size[1], 0.5 * size[2]
    else:
        lo0, lo1, lo2 = -0.5 * size[0], -0.5 * size[1], hmin - 1e-4
        hi0, hi1, hi2 = 0.5 * size[0], 0.5 * size[1], hmax + 1e-4
    tnear = -_INF
    tfar = _INF
    axis = 0
    o = (ox, oy, oz)
    d = (dx, dy, dz)
    lo = (lo0, lo1, lo2)
    hi = (hi0, hi1, hi2)
    for a in range(3):
        if abs(d[a]) < 1e-15:
            if o[a] < lo[a] or o[a] > hi[a]:
                return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
            continue
        t1 = (lo[a] - o[a]) / d[a]
        t2 = (hi[a] - o[a]) / d[a]
        if t1 > t2:
            t1, t2 = t2, t1
        if t1 > tnear:
            tnear = t1
            axis = a
        if t2 < tfar:
            tfar = t2
    if tnear > tfar or tfar <= _TMIN:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    if kind == 1:
        t = tnear if tnear > _TMIN else tfar
        if t >= tbest:
            return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
        p = (ox + t * dx, oy + t * dy, oz + t * dz)
        n = [0.0, 0.0, 0.0]
        n[axis] = -1.0 if d[axis] > 0 else 1.0
        ua = (axis + 1) % 3
        va = (axis + 2) % 3
        return t, n[0], n[1], n[2], p[ua] - lo[ua], p[va] - lo[va]
    # heightfield: march the slab, then bisect the first sign change of z - h(x, y)
    ta = max(tnear, _TMIN)
    tb = min(tfar, tbest)
    if ta >= tb:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    n_steps = 32
    prev_t = ta
    prev_f = oz + ta * dz - _hf_height(hf, size[0], size[1], ox + ta * dx, oy + ta * dy)
    hit = -1.0
    for k in range(1, n_steps + 1):
        t = ta + (tb - ta) * k / n_steps
        f = oz + t * dz - _hf_height(hf, size[0], size[1], ox + t * dx, oy + t * dy)
        if (f <= 0.0) != (prev_f <= 0.0):
            lo_t, hi_t, f_lo = prev_t, t, prev_f
            for _ in range(18):
                mid = 0.5 * (lo_t + hi_t)
                fm = oz + mid * dz - _hf_height(hf, size[0], size[1], ox + mid * dx, oy + mid * dy)
                if (fm <= 0.0) == (f_lo <= 0.0):
                    lo_t, f_lo = mid, fm
                else:
                    hi_t = mid
            hit = 0.5 * (lo_t + hi_t)
            break
        prev_t, prev_f = t, f
    if hit < 0.0:
        return _INF, 0.0, 0.0, 1.0, 0.0, 0.0
    x = ox + hit * dx
    y = oy + hit * dy
    e = 1e-3 * max(size[0], size[1])
    gx = (_hf_height(hf, size[0], size[1], x + e, y) - _hf_height(hf, size[0], size[1], x - e, y)) / (2 * e)
    gy = (_hf_height(hf, size[0], size[1], x, y + e) - _hf_height(hf, size[0], size[1], x, y - e)) / (2 * e)
    nn = math.sqrt(gx * gx + gy * gy + 1.0)
    return hit, -gx / nn, -gy / nn, 1.0 / nn, x + 0.5 * size[0], y + 0.5 * size[1]


@nb.njit(cache=True)
def _cast_one(cx_w, cy_w, cz_w, dwx, dwy, dwz, kinds, R_wl, pos, sizes, hf_index, hf_atlas, hf_range,
              tex_index, tex_atlas, tex_size):
    """Closest hit of one world ray: (t, X(3), n(3), albedo, object id)."""
    best_t = _INF
    best_id = -1
    bnx = 0.0
    bny = 0.0
    bnz = 0.0
    bu = 0.0
    bv = 0.0
    for k in range(kinds.shape[0]):
        R = R_wl[k]
        px = cx_w - pos[k, 0]
        py = cy_w - pos[k, 1]
        pz = cz_w - pos[k, 2]
        ox = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz
        oy = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz
        oz = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz
        dx = R[0, 0] * dwx + R[0, 1] * dwy + R[0, 2] * dwz
        dy = R[1, 0] * dwx + R[1, 1] * dwy + R[1, 2] * dwz
        dz = R[2, 0] * dwx + R[2, 1] * dwy + R[2, 2] * dwz
        hi = hf_index[k]
        hf = hf_atlas[max(hi, 0)]
        t, nx, ny, nz, u, v = _intersect(kinds[k], sizes[k], hf, hf_range[k, 0], hf_range[k, 1],
                                         ox, oy, oz, dx, dy, dz, best_t)
        if t < best_t:
            best_t = t
            best_id = k
            # back to world axes: n_w = R_wlᵀ n_l
            bnx = R[0, 0] * nx + R[1, 0] * ny + R[2, 0] * nz
            bny = R[0, 1] * nx + R[1, 1] * ny + R[2, 1] * nz
            bnz = R[0, 2] * nx + R[1, 2] * ny + R[2, 2] * nz
            bu = u
            bv = v
    if best_id < 0:
        return _INF, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1
    ti = tex_index[best_id]
    ts = tex_atlas.shape[1]
    albedo = _bilinear_wrap(tex_atlas[ti], bu / tex_size[ti, 0] * ts, bv / tex_size[ti, 1] * ts)
    return (best_t, cx_w + best_t * dwx, cy_w + best_t * dwy, cz_w + best_t * dwz, bnx, bny, bnz, albedo, best_id)


@nb.njit(cache=True, parallel=True)
def cast_rays_kernel(R_cw, c_w, fx, fy, cx, cy, kinds, R_wl, pos, sizes, hf_index, hf_atlas, hf_range,
                     tex_index, tex_atlas, tex_size, out_z, out_X, out_n, out_albedo, out_id):
    """Cast one ray a pixel of a pinhole camera (pose R_cw: camera → world, centre c_w).

    Fills ``out_z`` (depth along the optical axis, inf when nothing is hit), ``out_X`` / ``out_n``
    (world hit point and unit normal, [H, W, 3]), ``out_albedo`` and ``out_id`` (object index, -1).
    """
    h, w = out_z.shape
    for yy in nb.prange(h):
        for xx in range(w):
            ux = (xx - cx) / fx
            uy = (yy - cy) / fy
            nrm = math.sqrt(ux * ux + uy * uy + 1.0)
            ux /= nrm
            uy /= nrm
            uz = 1.0 / nrm
            dwx = R_cw[0, 0] * ux + R_cw[0, 1] * uy + R_cw[0, 2] * uz
            dwy = R_cw[1, 0] * ux + R_cw[1, 1] * uy + R_cw[1, 2] * uz
            dwz = R_cw[2, 0] * ux + R_cw[2, 1] * uy + R_cw[2, 2] * uz
            t, X0, X1, X2, n0, n1, n2, alb, oid = _cast_one(c_w[0], c_w[1], c_w[2], dwx, dwy, dwz, kinds, R_wl,
                                                            pos, sizes, hf_index, hf_atlas, hf_range, tex_index,
                                                            tex_atlas, tex_size)
            out_id[yy, xx] = oid
            out_albedo[yy, xx] = alb
            out_z[yy, xx] = t * uz
            out_X[yy, xx, 0] = X0
            out_X[yy, xx, 1] = X1
            out_X[yy, xx, 2] = X2
            out_n[yy, xx, 0] = n0
            out_n[yy, xx, 1] = n1
            out_n[yy, xx, 2] = n2


@nb.njit(cache=True, parallel=True)
def shade_kernel(X, n, albedo, oid, ambient, background_albedo, R_pw, c_p, pattern, pfx, pfy, pcx, pcy,
                 shadow, sfx, sfy, scx, scy, power, out_A, out_P):
    """Ambient and projector irradiance of each camera pixel (DESIGN §5).

    ``out_A = ambient·albedo``; ``out_P = power·pattern(u, v)·albedo·cosθ / r²`` where the
    projector sees the point (not outside its field of view, not behind a nearer surface of
    ``shadow``: projector-frame depth map). Pixels with no hit get background albedo and P = 0.
    """
    h, w = oid.shape
    sh, sw = shadow.shape
    for yy in nb.prange(h):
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
@nb.njit(cache=True, inline="always")
def _lf(s, la, b, tau, k):
    if tau > 0.0:
        return la + b * (s - tau) + k * math.exp(-s / tau)
    return la + b * s


@nb.njit(cache=True)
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
    if tau > 0.0 and b == 0.0 and drift == 0.0:
        ratio = (lf0 - la) / (level - la)
        if ratio > 1.0:
            return min(tau * math.log(ratio), dt)
    s = dt * g0 / (g0 - g1)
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
        if abs(s_new - s) < 1e-10:
            s = s_new
            break
        s = s_new
    return s


@nb.njit(cache=True, parallel=True)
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
    n_pix = lf.shape[0]
    n_steps = ta.shape[0]
    per = (n_pix + n_ranges - 1) // n_ranges
    for r in nb.prange(n_ranges):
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
                a0 = A[g, i]
                a1 = A[g + 1, i]
                p0 = P[g, i]
                p1 = P[g + 1, i]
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


@nb.njit(cache=True)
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
