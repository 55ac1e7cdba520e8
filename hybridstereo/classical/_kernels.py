"""Numba kernels of the classical track (census SGM, reconstruction, demodulation).

Every kernel takes checked, C-contiguous, typed arrays and writes into preallocated
outputs; the plain NumPy references in :mod:`._reference` define what they compute and
the tests compare the two.

Layouts: census codes ``[H, W]`` uint64; matching costs ``[H, W, D]`` uint8 (Hamming
distance of the left code at x and the right code at x - d; ``n_bits`` where x - d < 0);
aggregated costs ``[H, W, D]`` uint16 (sum over paths); path costs are in
uint16 buffers with a large sentinel at d = -1 and d = D.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba import types
from numba.extending import intrinsic

_SENTINEL = np.uint16(0x7FFF)  # path cost outside [0, D); + P1 (<= 1000) fits uint16
_ROWS = 4  # rows swept together by the horizontal pass (hides the path recurrence latency)


@intrinsic
def _popcount64(typingctx, value):
    """Population count of a uint64 (LLVM ctpop; vectorises to VPOPCNTQ where present)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return sig, codegen


# ----------------------------------------------------------------------------- census
@nb.njit(parallel=True, cache=True)
def census_kernel(img, win_h, win_w, use_mean, out):
    """Census codes of a uint8 image (replicated border).

    Bit k (row-major over the window, centre skipped) is 1 when the neighbour is
    brighter than the reference: the centre pixel (``use_mean=False``) or the window
    mean (``use_mean=True``, compared as ``n·I > sum`` in integers). The window has at
    most 65 pixels (a 64-bit code), so ``n·I`` and the sum fit int16 and the codes
    are built as four uint16 planes of 16 bits (16 lanes per AVX2 vector instead of 4).
    """
    h, w = img.shape
    ry = win_h // 2
    rx = win_w // 2
    n = win_h * win_w
    n_bits = n - 1
    wp = w + 2 * rx
    pad = np.empty((h + 2 * ry, wp), np.int16)
    for yp in nb.prange(h + 2 * ry):
        y = min(max(yp - ry, 0), h - 1)
        for xp in range(wp):
            pad[yp, xp] = np.int16(img[y, min(max(xp - rx, 0), w - 1)])
    scale = np.int16(n if use_mean else 1)
    for y in nb.prange(h):
        ref = np.empty(w, np.int16)
        planes = np.zeros((4, w), np.uint16)  # plane j holds code bits 16 j … 16 j + 15
        scaled = np.empty(wp, np.int16)
        if use_mean:
            col = np.zeros(wp, np.int16)
            for dy in range(win_h):
                src = pad[y + dy]
                for xp in range(wp):
                    col[xp] = np.int16(col[xp] + src[xp])
            for x in range(w):
                ref[x] = col[x]
            for dx in range(1, win_w):
                for x in range(w):
                    ref[x] = np.int16(ref[x] + col[x + dx])
        else:
            src = pad[y + ry]
            for x in range(w):
                ref[x] = src[x + rx]
        k = 0
        for dy in range(win_h):
            src = pad[y + dy]
            for xp in range(wp):
                scaled[xp] = np.int16(src[xp] * scale)
            for dx in range(win_w):
                if dy == ry and dx == rx:
                    continue
                plane = planes[(n_bits - 1 - k) // 16]  # the k-th bit ends at position n_bits - 1 - k
                k += 1
                for x in range(w):
                    bit = np.uint16(1) if scaled[x + dx] > ref[x] else np.uint16(0)
                    plane[x] = np.uint16(np.uint16(plane[x] << np.uint16(1)) | bit)
        for x in range(w):
            out[y, x] = ((np.uint64(planes[3, x]) << np.uint64(48)) | (np.uint64(planes[2, x]) << np.uint64(32))
                         | (np.uint64(planes[1, x]) << np.uint64(16)) | np.uint64(planes[0, x]))


@nb.njit(cache=True, inline="always")
def _cost_row(cl, cr, y, n_disp, n_bits, cost):
    """Hamming costs of row y into ``cost[W, D]`` (uint8)."""
    w = cl.shape[1]
    yu = np.uint64(y)
    for xs in range(w):
        x = np.uint64(xs)
        c0 = cl[yu, x]
        dmax = min(n_disp, xs + 1)
        row = cost[x]
        for d in range(dmax):
            row[d] = np.uint8(_popcount64(c0 ^ cr[yu, np.uint64(xs - d)]))
        for d in range(dmax, n_disp):
            row[d] = np.uint8(n_bits)


@nb.njit(cache=True)
def cost_volume_kernel(cl, cr, n_disp, n_bits, cost):
    """Full cost volume ``cost[H, W, D]`` (used by tests and the 8-path variant)."""
    for y in range(cl.shape[0]):
        _cost_row(cl, cr, y, n_disp, n_bits, cost[y])


def _make_path_step(accumulate: bool):
    """SGM recurrence step that adds to (``accumulate``) or sets the aggregate.

    The flag is a compile-time constant of the returned kernel: a run-time branch in
    the d loop stops LLVM from vectorising it (measured 40x slower).
    """

    @nb.njit(cache=True, inline="always")
    def step(cost, prev, cur, acc, p1, p2, n_disp):
        """One step along a path; returns min_d of the new path costs.

        ``prev``/``cur`` are uint16 ``[D + 3]``: path costs at 1..D, the sentinel
        ``_SENTINEL`` at 0 and D + 1, and the minimum over d at D + 2. Path costs stay
        below 62 + P2 (<= 4062), so uint16 arithmetic never wraps.
        """
        minprev = prev[n_disp + 2]
        q1 = np.uint16(p1)
        base = np.uint16(minprev + np.uint16(p2))
        mn = np.uint16(0x7FFF)
        for d in range(n_disp):
            m = min(min(prev[d + 1], np.uint16(prev[d] + q1)), min(np.uint16(prev[d + 2] + q1), base))
            v = np.uint16(np.uint16(m - minprev) + np.uint16(cost[d]))
            cur[d + 1] = v
            if accumulate:
                acc[d] = np.uint16(acc[d] + v)
            else:
                acc[d] = v
            mn = min(mn, v)
        cur[n_disp + 2] = mn
        return mn

    return step


_path_step_set = _make_path_step(False)
_path_step_add = _make_path_step(True)


@nb.njit(cache=True, inline="always")
def _path_start(cost, cur, acc, n_disp):
    """First step of a path (no predecessor): the path cost is the matching cost."""
    mn = np.uint16(0x7FFF)
    for d in range(n_disp):
        v = np.uint16(cost[d])
        cur[d + 1] = v
        acc[d] = np.uint16(acc[d] + v)
        mn = min(mn, v)
    cur[0] = _SENTINEL
    cur[n_disp + 1] = _SENTINEL
    cur[n_disp + 2] = mn
    return mn


@nb.njit(cache=True, inline="always")
def _reset_path(buf, n_disp):
    buf[0] = _SENTINEL
    buf[n_disp + 1] = _SENTINEL
    for d in range(1, n_disp + 1):
        buf[d] = 0
    buf[n_disp + 2] = 0


@nb.njit(cache=True, inline="always")
def _p2_at(img, y, x, yp, xp, p2_lut):
    """P2 between pixels (y, x) and (yp, xp); a one-entry ``p2_lut`` is a constant P2 (no image reads)."""
    if p2_lut.shape[0] == 1:
        return p2_lut[0]
    a = np.int32(img[y, x])
    b = np.int32(img[yp, xp])
    return p2_lut[abs(a - b)]


@nb.njit(parallel=True, cache=True)
def horizontal_pass_kernel(cl, cr, img, n_disp, n_bits, p1, p2_lut, cost, agg):
    """Costs of every row plus the left→right and right→left paths (``agg`` = their sum).

    Groups of ``_ROWS`` rows run in parallel; inside a group the rows advance together
    so that the independent recurrences overlap.
    """
    h, w = cl.shape
    n_groups = (h + _ROWS - 1) // _ROWS
    for g in nb.prange(n_groups):
        y0 = g * _ROWS
        rows = min(_ROWS, h - y0)
        prev = np.empty((_ROWS, n_disp + 3), np.uint16)
        cur = np.empty((_ROWS, n_disp + 3), np.uint16)
        for r in range(rows):
            _cost_row(cl, cr, y0 + r, n_disp, n_bits, cost[y0 + r])
            _reset_path(prev[r], n_disp)
            _reset_path(cur[r], n_disp)
        for xs in range(w):
            x = np.uint64(xs)
            for r in range(rows):
                y = np.uint64(y0 + r)
                p2 = p2_lut[0] if xs == 0 else _p2_at(img, y, x, y, np.uint64(xs - 1), p2_lut)
                _path_step_set(cost[y, x], prev[r], cur[r], agg[y, x], p1, p2, n_disp)
            prev, cur = cur, prev
        for r in range(rows):
            _reset_path(prev[r], n_disp)
        for j in range(w):
            xs = w - 1 - j
            x = np.uint64(xs)
            for r in range(rows):
                y = np.uint64(y0 + r)
                p2 = p2_lut[0] if j == 0 else _p2_at(img, y, x, y, np.uint64(xs + 1), p2_lut)
                _path_step_add(cost[y, x], prev[r], cur[r], agg[y, x], p1, p2, n_disp)
            prev, cur = cur, prev


@nb.njit(cache=True, inline="always")
def _path_step_sum(cost, prev, cur, src, dst, p1, p2, n_disp):
    """Like the path step, but ``dst[d] = src[d] + new path cost`` (``dst`` may be ``src``)."""
    minprev = prev[n_disp + 2]
    q1 = np.uint16(p1)
    base = np.uint16(minprev + np.uint16(p2))
    mn = np.uint16(0x7FFF)
    for d in range(n_disp):
        m = min(min(prev[d + 1], np.uint16(prev[d] + q1)), min(np.uint16(prev[d + 2] + q1), base))
        v = np.uint16(np.uint16(m - minprev) + np.uint16(cost[d]))
        cur[d + 1] = v
        dst[d] = np.uint16(src[d] + v)
        mn = min(mn, v)
    cur[n_disp + 2] = mn


@nb.njit(cache=True, inline="always")
def _cost_row_rev(cl, cr, y, n_disp, n_bits, rev, cost):
    """Hamming costs of row y into ``cost[W, D]`` (uint8), vectorised over d.

    ``rev`` (uint64 ``[W]`` scratch) holds the right codes of the row reversed, so that
    ``cr[y, x - d] = rev[W - 1 - x + d]`` is read forwards in d.
    """
    w = cl.shape[1]
    crow = cr[y]
    for j in range(w):
        rev[j] = crow[w - 1 - j]
    lrow = cl[y]
    for xs in range(w):
        c0 = lrow[xs]
        dmax = min(n_disp, xs + 1)
        src = rev[w - 1 - xs:w - 1 - xs + dmax]
        row = cost[xs]
        for d in range(dmax):
            row[d] = np.uint8(_popcount64(c0 ^ src[d]))
        for d in range(dmax, n_disp):
            row[d] = np.uint8(n_bits)


@nb.njit(cache=True, inline="always")
def _refine(fin, dm, bd, best, uniqueness, subpixel):
    """Margin test and sub-pixel value of the winner ``bd`` (cost ``best``) of ``fin[0:dm]``."""
    second = np.uint16(0xFFFF)  # best outside bd ± 1: two plain (vectorised) min reductions
    for d in range(max(bd - 1, 0)):
        second = min(second, fin[d])
    for d in range(bd + 2, dm):
        second = min(second, fin[d])
    if bd < 2 and bd + 2 >= dm:
        margin = 1.0
    elif second == 0:
        margin = 0.0
    else:
        margin = 1.0 - np.float64(best) / np.float64(second)
    if dm < 2 or not margin > uniqueness:
        return -1, np.float32(np.nan), 0.0
    value = np.float32(bd)
    if subpixel and 0 < bd < dm - 1:
        c0 = np.float64(fin[bd - 1])
        c1 = np.float64(fin[bd])
        c2 = np.float64(fin[bd + 1])
        den = c0 - 2.0 * c1 + c2
        if den > 0:
            value = np.float32(bd + 0.5 * (c0 - c2) / den)
    return bd, value, margin


@nb.njit(cache=True, inline="always")
def _select_pixel(fin, dm, uniqueness, subpixel):
    """WTA on the final costs ``fin[0:dm]``: (d or -1 if rejected, sub-pixel d, margin).

    The winner is the smallest d of minimum cost; the margin ``1 - best/second`` uses
    the second best outside d ± 1 (1 when no such d exists, 0 when second is 0).
    """
    best = np.uint16(0xFFFF)
    for d in range(dm):
        best = min(best, fin[d])
    bd = dm
    for d in range(dm):
        bd = min(bd, d if fin[d] == best else dm)
    return _refine(fin, dm, np.int64(bd), best, uniqueness, subpixel)


@nb.njit(cache=True, inline="always")
def _right_keys(fin, dm, xs, rkey):
    """Fold the costs of left pixel xs into the right view's WTA keys ``cost << 8 | d``."""
    for d in range(dm):
        xr = np.uint64(xs - d)
        rkey[xr] = min(rkey[xr], (np.uint32(fin[d]) << np.uint32(8)) | np.uint32(d))


@nb.njit(cache=True, inline="always")
def _path_step_final(cost, prev, cur, src, fin, p1, p2, n_disp, d16, xs16, rcost, rdisp):
    """Last path step of a pixel x = ``xs16`` with its selection bookkeeping, all in uint16.

    Like :func:`_path_step_sum` (``fin[d] = src[d] + new path cost``); also lowers the
    right view's running minimum ``rcost[d]`` (and sets ``rdisp[d] = d`` where it drops:
    ties keep the smaller d, seen first) for the right pixel x - d, and returns the
    smallest ``fin[d]`` over d <= x (the disparities that exist).
    """
    minprev = prev[n_disp + 2]
    q1 = np.uint16(p1)
    base = np.uint16(minprev + np.uint16(p2))
    mn = np.uint16(0x7FFF)
    best = np.uint16(0xFFFF)
    for d in range(n_disp):
        m = min(min(prev[d + 1], base), np.uint16(min(prev[d], prev[d + 2]) + q1))
        v = np.uint16(np.uint16(m - minprev) + np.uint16(cost[d]))
        cur[d + 1] = v
        mn = min(mn, v)
        f = np.uint16(src[d] + v)
        fin[d] = f
        dd = d16[d]
        rc = rcost[d]
        rk = rdisp[d]
        rdisp[d] = dd if f < rc else rk
        rcost[d] = min(rc, f)
        best = min(best, np.uint16(0xFFFF) if dd > xs16 else f)
    cur[n_disp + 2] = mn
    return best


@nb.njit(cache=True, inline="always")
def _refine_pixel(fin, best, xs16, d16, n_disp, uniqueness, subpixel):
    """Selection of pixel x = ``xs16`` from its final costs ``fin[D]`` (valid for d <= x) and their minimum.

    Same result as :func:`_select_pixel` on ``fin[0:min(D, x + 1)]``, with fixed-length,
    branch-free uint16 loops: the winner is the smallest d of cost ``best``; the
    second best is the minimum over the valid d outside winner ± 1.
    """
    one = np.uint16(1)
    bd = np.uint16(0xFFFF)
    for d in range(n_disp):
        bd = min(bd, d16[d] if fin[d] == best else np.uint16(0xFFFF))
    lo = np.uint16(bd - one) if bd > 0 else np.uint16(0)  # valid d < lo or bd + 1 < d <= x
    hi = np.uint16(bd + one)
    second = np.uint16(0xFFFF)
    for d in range(n_disp):
        dd = d16[d]
        ok = (dd < lo) | ((dd > hi) & (dd <= xs16))
        second = min(second, fin[d] if ok else np.uint16(0xFFFF))
    b = np.int64(bd)
    dm = min(n_disp, np.int64(xs16) + 1)
    # branch-free from here (whether a pixel is kept is data-dependent: a branch mispredicts)
    ratio = np.float64(best) / (np.float64(second) if second != 0 else 1.0)
    margin = 1.0 if (b < 2) & (b + 2 >= dm) else (0.0 if second == 0 else 1.0 - ratio)
    keep = (dm >= 2) & (margin > uniqueness)
    c0 = np.float64(fin[max(b - 1, 0)])
    c1 = np.float64(fin[b])
    c2 = np.float64(fin[min(b + 1, n_disp - 1)])
    den = c0 - 2.0 * c1 + c2
    fitted = np.float32(b + 0.5 * (c0 - c2) / (den if den > 0 else 1.0))
    value = fitted if subpixel & (b > 0) & (b < dm - 1) & (den > 0) else np.float32(b)
    return (b if keep else -1), (value if keep else np.float32(np.nan)), (margin if keep else 0.0)


def disparity_tag(n_disp: int) -> tuple[tuple, tuple]:
    """D as the lengths of two short tuples (``D // 16 + 1`` and ``D % 16 + 1``); see :func:`sgm4_kernel`."""
    return (0,) * (n_disp // 16 + 1), (0,) * (n_disp % 16 + 1)


@nb.njit(cache=True, inline="always")
def _tag_disparities(d_hi, d_lo):
    return (len(d_hi) - 1) * 16 + len(d_lo) - 1


@nb.njit(cache=True)
def _sgm4_first(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state):
    """First half-sweep: rows top→middle (``part`` 0) or bottom→middle (1).

    Each group of ``_ROWS`` rows gets its costs and both horizontal paths (the rows
    advance together so that the independent recurrences overlap), then the vertical
    path of this part; ``agg`` receives the sum of the three paths.
    """
    n_disp = _tag_disparities(d_hi, d_lo)  # a compile-time constant: see sgm4_kernel
    h, w = img.shape
    half = (h + 1) // 2
    n_rows = half if part == 0 else h - half
    step = 1 if part == 0 else -1
    y_first = 0 if part == 0 else h - 1
    rev = np.empty(w, np.uint64)
    crow = np.empty((_ROWS, w, n_disp), np.uint8)  # local: LLVM then knows it aliases nothing
    hsum = np.empty((_ROWS, w, n_disp), np.uint16)
    prev = np.empty((_ROWS, n_disp + 3), np.uint16)
    cur = np.empty((_ROWS, n_disp + 3), np.uint16)
    vs = state[part]
    for x in range(w):
        _reset_path(vs[0, x], n_disp)
        _reset_path(vs[1, x], n_disp)
    for i0 in range(0, n_rows, _ROWS):
        rows = min(_ROWS, n_rows - i0)
        for r in range(rows):
            y = y_first + step * (i0 + r)
            _cost_row_rev(cl, cr, y, n_disp, n_bits, rev, crow[r])
            _reset_path(prev[r], n_disp)
            _reset_path(cur[r], n_disp)
        for xs in range(w):
            x = np.uint64(xs)
            for r in range(rows):
                y = np.uint64(y_first + step * (i0 + r))
                p2 = p2_lut[0] if xs == 0 else _p2_at(img, y, x, y, np.uint64(xs - 1), p2_lut)
                _path_step_set(crow[r, x], prev[r], cur[r], hsum[r, x], p1, p2, n_disp)
            prev, cur = cur, prev
        for r in range(rows):
            _reset_path(prev[r], n_disp)
        for j in range(w):
            xs = w - 1 - j
            x = np.uint64(xs)
            for r in range(rows):
                y = np.uint64(y_first + step * (i0 + r))
                p2 = p2_lut[0] if j == 0 else _p2_at(img, y, x, y, np.uint64(xs + 1), p2_lut)
                _path_step_add(crow[r, x], prev[r], cur[r], hsum[r, x], p1, p2, n_disp)
            prev, cur = cur, prev
        for r in range(rows):
            i = i0 + r
            y = np.uint64(y_first + step * i)
            yp = np.uint64(y_first + step * (i - 1))
            vp = vs[i % 2]
            vc = vs[1 - i % 2]
            for xs in range(w):
                x = np.uint64(xs)
                p2 = p2_lut[0] if i == 0 else _p2_at(img, y, x, yp, x, p2_lut)
                _path_step_sum(crow[r, x], vp[x], vc[x], hsum[r, x], agg[y, x], p1, p2, n_disp)


@nb.njit(cache=True)
def _sgm4_second(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state, select, uniqueness, subpixel,
                 lr_max_diff, min_bits, disp, conf):
    """Second half-sweep: the vertical path of ``part`` goes on over the other half.

    Row by row, the costs are computed again (cheaper than storing them) and each
    pixel's final costs (the three stored paths plus this one) are selected at once
    (``select``), or are written back into ``agg``.
    """
    n_disp = _tag_disparities(d_hi, d_lo)  # a compile-time constant: see sgm4_kernel
    h, w = img.shape
    half = (h + 1) // 2
    i_start = half if part == 0 else h - half  # steps this path has taken
    n_rows = h - half if part == 0 else half
    step = 1 if part == 0 else -1
    y_first = 0 if part == 0 else h - 1
    rev = np.empty(w, np.uint64)
    crow = np.empty((w, n_disp), np.uint8)
    fin = np.empty(n_disp, np.uint16)
    # right view's running minimum cost and its d, stored reversed (index W - 1 - x_right) so that each
    # left pixel lowers a contiguous run; the last D entries catch the d > x that do not exist
    rcost = np.empty(w + n_disp, np.uint16)
    rdisp = np.empty(w + n_disp, np.uint16)
    best_d = np.empty(w, np.int64)
    d16 = np.arange(n_disp).astype(np.uint16)  # d as a loaded vector, not a 64-bit induction variable
    vs = state[part]
    for k in range(n_rows):
        i = i_start + k
        y = y_first + step * i
        yu = np.uint64(y)
        yp = np.uint64(y - step)
        _cost_row_rev(cl, cr, y, n_disp, n_bits, rev, crow)
        vp = vs[i % 2]
        vc = vs[1 - i % 2]
        if select:
            rcost[:] = np.uint16(0xFFFF)
            drow = disp[y]
            crow_conf = conf[y]
            for xs in range(w):
                x = np.uint64(xs)
                xs16 = np.uint16(xs)
                p2 = _p2_at(img, yu, x, yp, x, p2_lut)
                base = w - 1 - xs
                best = _path_step_final(crow[x], vp[x], vc[x], agg[yu, x], fin, p1, p2, n_disp, d16, xs16,
                                        rcost[base:base + n_disp], rdisp[base:base + n_disp])
                bd, value, margin = _refine_pixel(fin, best, xs16, d16, n_disp, uniqueness, subpixel)
                best_d[xs] = bd
                drow[xs] = value
                crow_conf[xs] = margin
            codes = cl[y]
            for xs in range(w):  # left-right check (the right view's minima are final now), texture check
                bd = best_d[xs]
                flat = _popcount64(codes[xs]) < np.uint64(min_bits)
                lr_bad = False
                if bd >= 0 and lr_max_diff >= 0:
                    lr_bad = abs(np.int64(rdisp[w - 1 - (xs - bd)]) - bd) > lr_max_diff
                if flat or lr_bad:
                    drow[xs] = np.nan
                    crow_conf[xs] = 0.0
        else:
            for xs in range(w):
                x = np.uint64(xs)
                p2 = _p2_at(img, yu, x, yp, x, p2_lut)
                _path_step_sum(crow[x], vp[x], vc[x], agg[yu, x], agg[yu, x], p1, p2, n_disp)


@nb.njit(parallel=True, cache=True)
def sgm4_kernel(cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state, select, uniqueness, subpixel,
                lr_max_diff, min_bits, disp, conf):
    """Costs, the 4-path SGM and (``select``) the selection, in two parallel regions of two parts.

    Part 0 sweeps down from the top row, part 1 up from the bottom row. First each
    computes, for its half of the rows, the costs, both horizontal paths and its
    vertical path, and stores their sum in ``agg`` (uint16 ``[H, W, D]``). Then each
    carries its vertical path on through the other half, where the sum of the first
    part is waiting, and so holds the final costs of every row there: they are
    selected at once (``disp``/``conf`` ``[H, W]`` float32; uniqueness, sub-pixel,
    left-right check with ``lr_max_diff`` (-1: off), texture check with ``min_bits``
    (0: off)) or, without ``select``, written back into ``agg``. Costs are computed
    from the census codes where needed, never stored. ``state`` is uint16
    ``[2, 2, W, D + 3]``: previous/current vertical path costs of each part. The two
    parts have equal work, so two threads split it evenly.

    ``d_hi, d_lo = disparity_tag(D)`` give the number of disparities as the lengths of
    two tuples, which are part of their types: every D gets its own compiled kernel
    whose d loops have constant trip counts (fully unrolled, no remainder handling;
    the H-path step measured 25 % faster than with a run-time D). Two short tuples
    because a parallel region takes tuples of at most 100 elements. The first call
    with a new D compiles (seconds; cached on disk afterwards).
    """
    for part in nb.prange(2):
        _sgm4_first(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state)
    for part in nb.prange(2):
        _sgm4_second(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state, select, uniqueness, subpixel,
                     lr_max_diff, min_bits, disp, conf)


@nb.njit(parallel=True, cache=True)
def lr_check_kernel(disp, conf, best_d, right_key, lr_max_diff):
    """Reject pixels whose right-view winner at ``x - d`` differs from d by more than ``lr_max_diff``."""
    h, w = disp.shape
    n_blocks = right_key.shape[0]
    for y in nb.prange(h):
        for x in range(w):
            bd = best_d[y, x]
            if bd < 0:
                continue
            xr = x - bd
            key = right_key[0, y, xr]
            for b in range(1, n_blocks):
                key = min(key, right_key[b, y, xr])
            if abs(np.int64(key & np.uint32(0xFF)) - bd) > lr_max_diff:
                disp[y, x] = np.nan
                conf[y, x] = 0.0
                best_d[y, x] = -1


@nb.njit(parallel=True, cache=True)
def diagonal_pass_kernel(img, n_disp, p1, p2_lut, cost, agg, bufs):
    """Vertical and both diagonal paths, downwards then upwards (8-path mode).

    Rows are swept in order; the columns of one row run in parallel. ``bufs`` is
    uint16 ``[2, 3, W, D + 3]`` (previous/current row for the three directions).
    """
    h, w = img.shape
    for direction in range(2):
        prev = bufs[0]
        cur = bufs[1]
        for k in range(3):
            for x in range(w):
                _reset_path(prev[k, x], n_disp)
        for i in range(h):
            y = np.uint64(i if direction == 0 else h - 1 - i)
            yp = np.uint64(i - 1 if direction == 0 else h - i)
            for xs in nb.prange(w):
                x = np.uint64(xs)
                for k in range(3):
                    xp = xs - (k - 1)
                    if i == 0 or xp < 0 or xp >= w:
                        _path_start(cost[y, x], cur[k, x], agg[y, x], n_disp)
                    else:
                        p2 = _p2_at(img, y, x, yp, np.uint64(xp), p2_lut)
                        _path_step_add(cost[y, x], prev[k, np.uint64(xp)], cur[k, x], agg[y, x], p1, p2, n_disp)
            prev, cur = cur, prev


# ----------------------------------------------------------------------------- selection
@nb.njit(parallel=True, cache=True)
def select_kernel(agg, uniqueness, subpixel, disp, conf, best_d, right_key):
    """Selection on a stored aggregate ``agg[H, W, D]`` (8-path mode); see :func:`sgm4_kernel`.

    ``right_key`` is uint32 ``[1, H, W]``.
    """
    h, w, n_disp = agg.shape
    for y in nb.prange(h):
        rk = right_key[0, y]
        rk[:] = np.uint32(0xFFFFFFFF)
        for xs in range(w):
            fin = agg[y, np.uint64(xs)]
            dm = min(n_disp, xs + 1)
            bd, value, margin = _select_pixel(fin, dm, uniqueness, subpixel)
            best_d[y, xs] = bd
            disp[y, xs] = value
            conf[y, xs] = margin
            _right_keys(fin, dm, xs, rk)


@nb.njit(cache=True)
def speckle_kernel(disp, max_size, max_diff, labels, pending, members):
    """Set to NaN the 4-connected regions (|Δd| ≤ ``max_diff``) smaller than ``max_size``.

    ``labels`` (int32 ``[H, W]``), ``pending`` and ``members`` (int32 ``[H·W]``) are
    scratch buffers. Returns the number of pixels removed.
    """
    h, w = disp.shape
    labels[:, :] = 0
    removed = 0
    n_label = 0
    for y0 in range(h):
        for x0 in range(w):
            if labels[y0, x0] != 0 or np.isnan(disp[y0, x0]):
                continue
            n_label += 1
            labels[y0, x0] = n_label
            pending[0] = y0 * w + x0
            top = 1
            count = 0
            while top > 0:
                top -= 1
                idx = pending[top]
                members[count] = idx
                count += 1
                y = idx // w
                x = idx - y * w
                dv = disp[y, x]
                for k in range(4):
                    yy = y + (1 if k == 0 else (-1 if k == 1 else 0))
                    xx = x + (1 if k == 2 else (-1 if k == 3 else 0))
                    if yy < 0 or yy >= h or xx < 0 or xx >= w or labels[yy, xx] != 0:
                        continue
                    nv = disp[yy, xx]
                    if np.isnan(nv) or abs(nv - dv) > max_diff:
                        continue
                    labels[yy, xx] = n_label
                    pending[top] = yy * w + xx
                    top += 1
            if count < max_size:
                removed += count
                for i in range(count):
                    idx = members[i]
                    y = idx // w
                    disp[y, idx - y * w] = np.nan
    return removed


# ----------------------------------------------------------------------------- reconstruction
@nb.njit(cache=True)
def leaky_integrate_kernel(x, y, t, p, log_state, t_state, log_frame, alpha_per_us, c_on, c_off):
    """Per-pixel complementary filter (Scheerlinck et al. 2018), O(1) per event.

    For each event at pixel q and time t: decay ``log_state[q]`` towards
    ``log_frame[q]`` by ``exp(-alpha·(t - t_state[q]))``, then add ``+c_on`` (ON) or
    ``-c_off`` (OFF) and set ``t_state[q] = t``. ``log_frame`` is 0 for the pure
    high-pass filter. States are ``[H, W]`` float64 / int64.
    """
    for i in range(t.shape[0]):
        yy = y[i]
        xx = x[i]
        dt = t[i] - t_state[yy, xx]
        base = log_frame[yy, xx]
        state = base + (log_state[yy, xx] - base) * np.exp(-alpha_per_us * dt)
        log_state[yy, xx] = state + (c_on if p[i] else -c_off)
        t_state[yy, xx] = t[i]


# ----------------------------------------------------------------------------- demodulation
@nb.njit(cache=True, fastmath=True)
def lock_in_kernel(t_us, p, period_us):
    """``Σ s_k·cos θ_k`` and ``Σ s_k·sin θ_k`` with θ = 2π·(t mod T)/T and s = ±1 (ON/OFF)."""
    re = 0.0
    im = 0.0
    scale = 2.0 * np.pi / period_us
    for i in range(t_us.shape[0]):
        theta = (np.float64(t_us[i]) % period_us) * scale
        s = 1.0 if p[i] else -1.0
        re += s * np.cos(theta)
        im += s * np.sin(theta)
    return re, im
