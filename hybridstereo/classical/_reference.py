"""Plain NumPy references of the Numba kernels in :mod:`._kernels` (slow; for tests).

They compute the same integers (census codes, costs, aggregated costs) and the same
selection, written for clarity rather than speed.
"""

from __future__ import annotations

import numpy as np


def census_reference(img: np.ndarray, win_h: int, win_w: int, use_mean: bool) -> np.ndarray:
    """Census codes ``[H, W]`` uint64 (replicated border, row-major bits, centre skipped)."""
    img = np.asarray(img).astype(np.int64)
    h, w = img.shape
    ry, rx = win_h // 2, win_w // 2
    padded = np.pad(img, ((ry, ry), (rx, rx)), mode="edge")
    shifts = [padded[ry + dy:ry + dy + h, rx + dx:rx + dx + w]
              for dy in range(-ry, ry + 1) for dx in range(-rx, rx + 1)]
    if use_mean:
        ref, scale = np.sum(shifts, axis=0), win_h * win_w
    else:
        ref, scale = img, 1
    code = np.zeros((h, w), dtype=np.uint64)
    for k, (dy, dx) in enumerate((dy, dx) for dy in range(-ry, ry + 1) for dx in range(-rx, rx + 1)):
        if dy == 0 and dx == 0:
            continue
        code = (code << np.uint64(1)) | (shifts[k] * scale > ref).astype(np.uint64)
    return code


def cost_volume_reference(cl: np.ndarray, cr: np.ndarray, n_disp: int, n_bits: int) -> np.ndarray:
    """Hamming costs ``[H, W, D]`` uint8; ``n_bits`` where x - d < 0."""
    h, w = cl.shape
    cost = np.full((h, w, n_disp), n_bits, dtype=np.uint8)
    for d in range(min(n_disp, w)):
        x = np.bitwise_xor(cl[:, d:], cr[:, :w - d])
        cost[:, d:, d] = np.bitwise_count(x).astype(np.uint8)
    return cost


def _path(cost: np.ndarray, p1: int, p2: np.ndarray) -> np.ndarray:
    """One SGM path along axis 0 of ``cost[L, D]`` with per-step P2 ``p2[L]`` (p2[0] unused)."""
    length, n_disp = cost.shape
    out = np.zeros((length, n_disp), dtype=np.int64)
    out[0] = cost[0]
    big = np.int64(1 << 28)
    for i in range(1, length):
        prev = out[i - 1]
        minus = np.concatenate([[big], prev[:-1]]) + p1
        plus = np.concatenate([prev[1:], [big]]) + p1
        m = np.minimum(np.minimum(prev, minus), np.minimum(plus, prev.min() + p2[i]))
        out[i] = cost[i] + m - prev.min()
    return out


def aggregate_reference(cost: np.ndarray, img: np.ndarray, p1: int, p2_lut: np.ndarray,
                        n_paths: int) -> np.ndarray:
    """Sum over 3, 4 (horizontal, vertical) or 8 (plus diagonal) SGM paths, ``[H, W, D]`` int64.

    With 3 paths the vertical path comes from the nearer border: the top ``(H + 1) // 2``
    rows and the rest are two separate images, one swept down, one up.
    """
    h, w, n_disp = cost.shape
    img = np.asarray(img).astype(np.int64)
    if n_paths == 3:
        half = (h + 1) // 2
        top = _aggregate_lines(cost[:half], img[:half], p1, p2_lut, [(0, 1), (0, -1), (1, 0)])
        bottom = _aggregate_lines(cost[half:], img[half:], p1, p2_lut, [(0, 1), (0, -1), (-1, 0)])
        return np.concatenate([top, bottom])
    directions = [(0, 1), (0, -1), (1, 0), (-1, 0)]
    if n_paths == 8:
        directions += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    return _aggregate_lines(cost, img, p1, p2_lut, directions)


def _aggregate_lines(cost: np.ndarray, img: np.ndarray, p1: int, p2_lut: np.ndarray, directions) -> np.ndarray:
    """Sum of the SGM paths along ``directions`` (dy, dx) over every line of each, ``[H, W, D]`` int64."""
    h, w, n_disp = cost.shape
    total = np.zeros((h, w, n_disp), dtype=np.int64)
    for dy, dx in directions:
        # walk every line of this direction from its start pixel
        starts = set()
        for y in range(h):
            for x in range(w):
                yp, xp = y - dy, x - dx
                if not (0 <= yp < h and 0 <= xp < w):
                    starts.add((y, x))
        for y0, x0 in sorted(starts):
            ys, xs = [], []
            y, x = y0, x0
            while 0 <= y < h and 0 <= x < w:
                ys.append(y)
                xs.append(x)
                y, x = y + dy, x + dx
            ys, xs = np.array(ys), np.array(xs)
            grad = np.zeros(ys.size, dtype=np.int64)
            grad[1:] = np.abs(img[ys[1:], xs[1:]] - img[ys[:-1], xs[:-1]])
            total[ys, xs] += _path(cost[ys, xs].astype(np.int64), p1, p2_lut[grad].astype(np.int64))
    return total


def select_reference(agg: np.ndarray, n_disp: int, uniqueness: float, lr_max_diff: int,
                     subpixel: bool) -> tuple[np.ndarray, np.ndarray]:
    """WTA, uniqueness margin, LR check and parabola refinement (see ``select_kernel``)."""
    h, w, _ = agg.shape
    agg = agg.astype(np.int64)
    disp = np.full((h, w), np.nan, dtype=np.float32)
    conf = np.zeros((h, w), dtype=np.float32)
    for y in range(h):
        right = [int(np.argmin([agg[y, xr + d, d] for d in range(min(n_disp, w - xr))])) for xr in range(w)]
        for x in range(w):
            dm = min(n_disp, x + 1)
            s = agg[y, x, :dm]
            bd = int(np.argmin(s))
            best = s[bd]
            others = [s[d] for d in range(dm) if abs(d - bd) > 1]
            if not others:
                margin = 1.0
            elif min(others) == 0:
                margin = 0.0
            else:
                margin = 1.0 - best / min(others)
            ok = dm > 1 and margin > uniqueness
            if ok and lr_max_diff >= 0:
                ok = abs(right[x - bd] - bd) <= lr_max_diff
            if not ok:
                continue
            value = float(bd)
            if subpixel and 0 < bd < dm - 1:
                den = s[bd - 1] - 2 * s[bd] + s[bd + 1]
                if den > 0:
                    value = bd + 0.5 * (s[bd - 1] - s[bd + 1]) / den
            disp[y, x] = value
            conf[y, x] = margin
    return disp, conf


def speckle_reference(disp: np.ndarray, max_size: int, max_diff: float) -> np.ndarray:
    """Copy of ``disp`` with small 4-connected regions (|Δd| ≤ max_diff) set to NaN."""
    out = np.array(disp, dtype=np.float32, copy=True)
    h, w = out.shape
    seen = np.zeros((h, w), dtype=bool)
    for y0 in range(h):
        for x0 in range(w):
            if seen[y0, x0] or np.isnan(out[y0, x0]):
                continue
            region, todo = [], [(y0, x0)]
            seen[y0, x0] = True
            while todo:
                y, x = todo.pop()
                region.append((y, x))
                for yy, xx in ((y + 1, x), (y - 1, x), (y, x + 1), (y, x - 1)):
                    if (0 <= yy < h and 0 <= xx < w and not seen[yy, xx] and not np.isnan(disp[yy, xx])
                            and abs(float(disp[yy, xx]) - float(disp[y, x])) <= max_diff):
                        seen[yy, xx] = True
                        todo.append((yy, xx))
            if len(region) < max_size:
                for y, x in region:
                    out[y, x] = np.nan
    return out


def leaky_integrate_reference(events, shape, alpha_per_us, c_on, c_off, log_frame=None, t0_us=0):
    """Log-intensity state and last-update times after integrating ``events`` one by one."""
    log_state = np.zeros(shape, dtype=np.float64)
    t_state = np.full(shape, t0_us, dtype=np.int64)
    base = np.zeros(shape) if log_frame is None else log_frame
    for e in events:
        yy, xx, t = int(e["y"]), int(e["x"]), int(e["t"])
        decay = np.exp(-alpha_per_us * (t - t_state[yy, xx]))
        log_state[yy, xx] = base[yy, xx] + (log_state[yy, xx] - base[yy, xx]) * decay + (c_on if e["p"] else -c_off)
        t_state[yy, xx] = t
    return log_state, t_state


def lock_in_reference(t_us: np.ndarray, p: np.ndarray, f_hz: float) -> complex:
    """``Σ s_k·exp(−i·2π·f·t_k)`` with s = +1 for ON, −1 for OFF."""
    s = np.where(np.asarray(p) > 0, 1.0, -1.0)
    theta = 2.0 * np.pi * np.mod(np.asarray(t_us, dtype=np.float64), 1e6 / f_hz) * f_hz * 1e-6
    return complex(np.sum(s * np.exp(-1j * theta)))
