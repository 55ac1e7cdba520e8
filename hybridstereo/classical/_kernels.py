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
from llvmlite import ir
from numba import types
from numba.core import cgutils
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


def _tag_count(d_hi, d_lo) -> int:
    """D from the types of the two tuples made by :func:`disparity_tag`."""
    return (len(d_hi) - 1) * 16 + len(d_lo) - 1


_LANES = 16  # uint16 lanes per vector chunk of the IR steps (one AVX2 register)


class _Lanes:
    """LLVM IR over the D uint16 lanes of a pixel, in chunks of ``_LANES`` (the last one shorter).

    Power-of-two chunks keep the code one register per chunk for any D (a 96- or
    192-lane LLVM vector legalises badly). Values are lists of chunk vectors.
    """

    def __init__(self, context, builder, sig, args, names, n):
        self.c, self.b = context, builder
        self.arrays = dict(zip(names, zip(sig.args, args)))
        self.chunks = [(o, min(_LANES, n - o)) for o in range(0, n, _LANES)]
        self.u16 = ir.IntType(16)

    def _ptr(self, name, offset, count=None):
        aryty, ary = self.arrays[name]
        data = self.c.make_array(aryty)(self.c, self.b, value=ary).data
        ptr = self.b.gep(data, [ir.Constant(ir.IntType(64), offset)])
        return ptr if count is None else self.b.bitcast(ptr, ir.VectorType(data.type.pointee, count).as_pointer())

    def load(self, name, offset=0):
        """Elements ``offset … offset + D - 1`` of a 1-D array (uint8 widened to uint16)."""
        out = []
        for o, k in self.chunks:
            v = self.b.load(self._ptr(name, offset + o, k), align=1)
            out.append(v if v.type.element == self.u16 else self.b.zext(v, ir.VectorType(self.u16, k)))
        return out

    def store(self, vecs, name, offset=0, streaming=False):
        """Store D lanes; ``streaming``: non-temporal stores (no read of the lines first, the data
        skips the caches), for a caller that guarantees 32-byte aligned chunks."""
        for (o, k), v in zip(self.chunks, vecs):
            inst = self.b.store(v, self._ptr(name, offset + o, k), align=32 if streaming else 1)
            if streaming:
                inst.set_metadata("nontemporal", self.b.module.add_metadata([ir.Constant(ir.IntType(32), 1)]))

    def load_scalar(self, name, index):
        return self.b.load(self._ptr(name, index), align=2)

    def store_scalar(self, value, name, index):
        self.b.store(value, self._ptr(name, index), align=2)

    def splat(self, x):
        return [self.b.shuffle_vector(
            self.b.insert_element(ir.Constant(ir.VectorType(self.u16, k), ir.Undefined), x,
                                  ir.Constant(ir.IntType(32), 0)),
            ir.Constant(ir.VectorType(self.u16, k), ir.Undefined),
            ir.Constant(ir.VectorType(ir.IntType(32), k), [0] * k)) for _, k in self.chunks]

    def const(self, values):
        return [ir.Constant(ir.VectorType(self.u16, k), [int(v) for v in values[o:o + k]]) for o, k in self.chunks]

    def map(self, fn, *vals):
        return [fn(*v) for v in zip(*vals)]

    def add(self, x, y):
        return self.map(self.b.add, x, y)

    def sub(self, x, y):
        return self.map(self.b.sub, x, y)

    def cmp(self, op, x, y):
        return self.map(lambda p, q: self.b.icmp_unsigned(op, p, q), x, y)

    def where(self, mask, x, y):
        return self.map(self.b.select, mask, x, y)

    def umin(self, x, y):
        return self.where(self.cmp("<", x, y), x, y)

    def first_set(self, masks):
        """Index of the first true lane of the D-lane mask (the chunk masks as one integer, count trailing zeros)."""
        n = sum(k for _, k in self.chunks)
        wide = ir.IntType(n)
        bits = None
        for (o, k), m in zip(self.chunks, masks):
            part = self.b.shl(self.b.zext(self.b.bitcast(m, ir.IntType(k)), wide), ir.Constant(wide, o))
            bits = part if bits is None else self.b.or_(bits, part)
        fn = cgutils.get_or_insert_function(self.b.module, ir.FunctionType(wide, [wide, ir.IntType(1)]),
                                            f"llvm.cttz.i{n}")
        first = self.b.call(fn, [bits, ir.Constant(ir.IntType(1), 0)])  # D when no lane is set
        return self.b.trunc(first, self.u16) if n > 16 else self.b.zext(first, self.u16) if n < 16 else first

    def min_all(self, vecs):
        """Smallest lane: full chunks folded lane-wise, then one horizontal reduction per chunk length."""
        acc = {}
        for (_, k), v in zip(self.chunks, vecs):
            acc[k] = v if k not in acc else self.b.select(self.b.icmp_unsigned("<", acc[k], v), acc[k], v)
        out = None
        for k, v in acc.items():
            fn = cgutils.get_or_insert_function(self.b.module, ir.FunctionType(self.u16, [v.type]),
                                                f"llvm.vector.reduce.umin.v{k}i16")
            m = self.b.call(fn, [v])
            out = m if out is None else self.b.select(self.b.icmp_unsigned("<", out, m), out, m)
        return out


def _path_ir(lanes, q1, q2, prev="prev", cur="cur", cost=None):
    """New path costs ``v[D]`` from ``prev`` and the costs (see :func:`_make_path_step`); stores ``cur``, returns v."""
    n = sum(k for _, k in lanes.chunks)
    minprev = lanes.load_scalar(prev, n + 2)
    m = lanes.umin(lanes.umin(lanes.load(prev, 1), lanes.splat(lanes.b.add(minprev, q2))),
                   lanes.add(lanes.umin(lanes.load(prev, 0), lanes.load(prev, 2)), lanes.splat(q1)))
    v = lanes.add(lanes.sub(m, lanes.splat(minprev)), lanes.load("cost") if cost is None else cost)
    lanes.store(v, cur, 1)
    return v


def _make_vector_step(mode: str):
    """SGM path step in LLVM IR over whole pixels (D a compile-time constant from the tag).

    The same integers as :func:`_make_path_step` (``mode`` "set": ``acc`` = the new path
    costs; "sum": ``dst = src`` + new path costs, ``dst`` may be ``src``);
    returns min_d of the new path costs (also stored at ``cur[D + 2]``). Written as
    vector loads, operations and stores because in the loop form LLVM tests before
    every step whether the buffers overlap (they never do), about as many instructions
    as the step itself. No bounds checks: ``prev`` and ``cur`` hold D + 3 entries, the
    other arrays D.
    """
    names = ("cost", "prev", "cur", "acc", "dst") if mode == "sum" else ("cost", "prev", "cur", "acc")

    def codegen(context, builder, sig, args):
        n = _tag_count(sig.args[-2], sig.args[-1])
        lanes = _Lanes(context, builder, sig, args, names, n)
        q1 = context.cast(builder, args[-4], sig.args[-4], types.uint16)
        q2 = context.cast(builder, args[-3], sig.args[-3], types.uint16)
        v = _path_ir(lanes, q1, q2)
        if mode == "set":
            lanes.store(v, "acc")
        else:
            lanes.store(lanes.add(lanes.load("acc"), v), "dst")
        mn = lanes.min_all(v)
        lanes.store_scalar(mn, "cur", n + 2)
        return mn

    if mode == "sum":
        def step(typingctx, cost, prev, cur, src, dst, p1, p2, d_hi, d_lo):
            return types.uint16(cost, prev, cur, src, dst, p1, p2, d_hi, d_lo), codegen
    else:
        def step(typingctx, cost, prev, cur, acc, p1, p2, d_hi, d_lo):
            return types.uint16(cost, prev, cur, acc, p1, p2, d_hi, d_lo), codegen

    return intrinsic(step)


_vector_step_set = _make_vector_step("set")
_vector_step_sum = _make_vector_step("sum")  # (cost, prev, cur, src, dst, p1, p2, d_hi, d_lo)


def _make_step_hv(streaming: bool):
    """The right→left step and the vertical step of one pixel, in LLVM IR (the comment above ``_vector_step_hv``).

    ``streaming`` stores ``agg`` with non-temporal stores: the 4-path matcher writes its
    [H, W, D] sums once and reads them back a half-sweep later, so bringing each line into the
    cache first only doubles the memory traffic. Valid only for D % 16 == 0 and a 32-byte
    aligned ``agg`` (every chunk then is), and the writes must be fenced (:func:`_store_fence`)
    before another thread reads them.
    """

    def step(typingctx, cost, prev_h, cur_h, hsum, prev_v, cur_v, agg, p1, p2_h, p2_v, d_hi, d_lo):
        def codegen(context, builder, sig, args):
            n = _tag_count(sig.args[-2], sig.args[-1])
            names = ("cost", "prev_h", "cur_h", "hsum", "prev_v", "cur_v", "agg")
            lanes = _Lanes(context, builder, sig, args, names, n)
            q1, q2h, q2v = (context.cast(builder, args[k], sig.args[k], types.uint16) for k in (7, 8, 9))
            cost_v = lanes.load("cost")
            v_h = _path_ir(lanes, q1, q2h, "prev_h", "cur_h", cost_v)
            lanes.store_scalar(lanes.min_all(v_h), "cur_h", n + 2)
            v_v = _path_ir(lanes, q1, q2v, "prev_v", "cur_v", cost_v)
            lanes.store_scalar(lanes.min_all(v_v), "cur_v", n + 2)
            lanes.store(lanes.add(lanes.add(lanes.load("hsum"), v_h), v_v), "agg", streaming=streaming)
            return context.get_dummy_value()

        return types.none(cost, prev_h, cur_h, hsum, prev_v, cur_v, agg, p1, p2_h, p2_v, d_hi, d_lo), codegen

    return intrinsic(step)


# A right→left step and the vertical step of the same pixel: ``agg[d] = hsum[d]`` (the left→right
# path) + both new path costs, with the costs loaded once and the sum of the two horizontal paths
# never stored. (cost, prev_h, cur_h, hsum, prev_v, cur_v, agg, p1, p2_h, p2_v, d_hi, d_lo)
_vector_step_hv = _make_step_hv(False)
_vector_step_hv_streaming = _make_step_hv(True)


@intrinsic
def _store_fence(typingctx):
    """A full memory fence (MFENCE on x86): orders the non-temporal stores before what follows."""

    def codegen(context, builder, sig, args):
        builder.fence("seq_cst")
        return context.get_dummy_value()

    return types.none(), codegen


def _select_ir(lanes, f, x):
    """Vector part of a pixel's selection on its final costs ``f`` (see :func:`_vector_select`)."""
    b = lanes.b
    n = sum(k for _, k in lanes.chunks)
    d = lanes.const(range(n))
    rc = lanes.load("rcost")
    lanes.store(lanes.where(lanes.cmp("<", f, rc), d, lanes.load("rdisp")), "rdisp")
    lanes.store(lanes.umin(rc, f), "rcost")
    none = lanes.splat(ir.Constant(lanes.u16, 0xFFFF))
    fv = lanes.where(lanes.cmp("<=", d, lanes.splat(x)), f, none)  # d <= x exists
    best = lanes.min_all(fv)
    bd = lanes.first_set(lanes.cmp("==", fv, lanes.splat(best)))
    one = ir.Constant(lanes.u16, 1)
    lo = b.select(b.icmp_unsigned(">", bd, ir.Constant(lanes.u16, 0)), b.sub(bd, one), ir.Constant(lanes.u16, 0))
    span = b.sub(b.add(bd, one), lo)  # d in [lo, bd + 1] is left out
    near = lanes.cmp("<=", lanes.sub(d, lanes.splat(lo)), lanes.splat(span))
    second = lanes.min_all(lanes.where(near, none, fv))
    return best, bd, second


_SELECT_RESULT = types.UniTuple(types.uint16, 3)


@intrinsic
def _vector_select(typingctx, fin, rcost, rdisp, xs, d_hi, d_lo):
    """Vector part of the selection of pixel x = ``xs`` from its final costs ``fin[D]``, in LLVM IR.

    Lowers the right view's running minimum ``rcost[d]`` (setting ``rdisp[d] = d``
    where it drops, so ties keep the d seen first) for the right pixel x - d; and
    returns, over the disparities d <= x that exist (``xs`` is x capped at D), (best
    cost, the smallest d of that cost, the best cost outside that d ± 1; 0xFFFF when
    there is none), all uint16.
    """

    def codegen(context, builder, sig, args):
        n = _tag_count(sig.args[-2], sig.args[-1])
        lanes = _Lanes(context, builder, sig, args, ("fin", "rcost", "rdisp"), n)
        x = context.cast(builder, args[3], sig.args[3], types.uint16)
        return context.make_tuple(builder, _SELECT_RESULT, list(_select_ir(lanes, lanes.load("fin"), x)))

    return _SELECT_RESULT(fin, rcost, rdisp, xs, d_hi, d_lo), codegen


@intrinsic
def _vector_step_select(typingctx, cost, prev, cur, src, fin, rcost, rdisp, p1, p2, xs, d_hi, d_lo):
    """Last path step of pixel x = ``xs`` with the vector part of its selection, in LLVM IR.

    Like the "sum" vector step into ``fin`` (``fin[d] = src[d]`` + new path cost),
    then :func:`_vector_select` on ``fin`` (without reloading it); same results.
    """

    def codegen(context, builder, sig, args):
        n = _tag_count(sig.args[-2], sig.args[-1])
        lanes = _Lanes(context, builder, sig, args, ("cost", "prev", "cur", "src", "fin", "rcost", "rdisp"), n)
        q1, q2, x = (context.cast(builder, args[k], sig.args[k], types.uint16) for k in (7, 8, 9))
        v = _path_ir(lanes, q1, q2)
        lanes.store_scalar(lanes.min_all(v), "cur", n + 2)
        f = lanes.add(lanes.load("src"), v)
        lanes.store(f, "fin")
        return context.make_tuple(builder, _SELECT_RESULT, list(_select_ir(lanes, f, x)))

    return _SELECT_RESULT(cost, prev, cur, src, fin, rcost, rdisp, p1, p2, xs, d_hi, d_lo), codegen


# ----------------------------------------------------------------------------- census
@nb.njit(cache=True)
def _census_rows(img, y_lo, y_hi, win_h, win_w, use_mean, out):
    """Census codes of rows ``[y_lo, y_hi)`` of a uint8 image ``img[H, W]`` into ``out[H, W]`` (replicated border).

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
    n_pad = y_hi - y_lo + 2 * ry
    pad = np.empty((n_pad, wp), np.int16)  # the rows needed, border replicated
    for i in range(n_pad):
        src = img[min(max(y_lo - ry + i, 0), h - 1)]
        row = pad[i]
        for xp in range(rx):
            row[xp] = np.int16(src[0])
            row[w + rx + xp] = np.int16(src[w - 1])
        for x in range(w):
            row[x + rx] = np.int16(src[x])
    scale = np.int16(n if use_mean else 1)
    ref = np.empty(w, np.int16)
    planes = np.empty((4, w), np.uint16)  # plane j holds code bits 16 j … 16 j + 15
    scaled = np.empty(wp, np.int16)
    col = np.empty(wp, np.int16)
    for y in range(y_lo, y_hi):
        rows = pad[y - y_lo:y - y_lo + win_h]
        planes[:, :] = 0
        if use_mean:
            col[:] = 0
            for dy in range(win_h):
                src = rows[dy]
                for xp in range(wp):
                    col[xp] = np.int16(col[xp] + src[xp])
            for x in range(w):
                ref[x] = col[x]
            for dx in range(1, win_w):
                for x in range(w):
                    ref[x] = np.int16(ref[x] + col[x + dx])
        else:
            src = rows[ry]
            for x in range(w):
                ref[x] = src[x + rx]
        k = 0
        for dy in range(win_h):
            src = rows[dy]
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
        codes = out[y]
        for x in range(w):
            codes[x] = ((np.uint64(planes[3, x]) << np.uint64(48)) | (np.uint64(planes[2, x]) << np.uint64(32))
                        | (np.uint64(planes[1, x]) << np.uint64(16)) | np.uint64(planes[0, x]))


@nb.njit(parallel=True, cache=True)
def census_kernel(imgs, win_h, win_w, use_mean, out):
    """Census codes of uint8 images ``imgs[N, H, W]`` into ``out[N, H, W]``; see :func:`_census_rows`.

    The top and bottom halves of every image run in one parallel loop.
    """
    n_img, h, _ = imgs.shape
    half = (h + 1) // 2
    for task in nb.prange(2 * n_img):
        i = task // 2
        y_lo = 0 if task % 2 == 0 else half
        _census_rows(imgs[i], y_lo, half if task % 2 == 0 else h, win_h, win_w, use_mean, out[i])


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
            m = min(min(prev[d + 1], base), np.uint16(min(prev[d], prev[d + 2]) + q1))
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
def _refine_tail(fin, best, bd16, second, xs, n_disp, uniqueness, subpixel):
    """Margin test and sub-pixel value of pixel x = ``xs`` from :func:`_vector_step_select`'s results.

    Same result as :func:`_select_pixel` on ``fin[0:min(D, x + 1)]``: (d or -1 if
    rejected, sub-pixel d or NaN, margin or 0), computed branch-free (whether a pixel
    is kept is data-dependent: a branch mispredicts).
    """
    b = np.int64(bd16)
    dm = min(n_disp, xs + 1)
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


@nb.njit(cache=True, inline="always")
def _row_checks(codes, best_d, rdisp, lr_max_diff, min_bits, drow, crow_conf):
    """Left-right check (the right view's minima of the row are final) and texture check of one row.

    ``best_d[W]`` are the row's winners (-1: rejected), ``rdisp`` the right view's winners stored
    reversed (see :func:`_sgm4_second`); failing pixels get NaN disparity and 0 confidence.
    """
    w = codes.shape[0]
    for xs in range(w):
        bd = best_d[xs]
        flat = _popcount64(codes[xs]) < np.uint64(min_bits)
        right_d = np.int64(rdisp[w - 1 - (xs - max(bd, 0))])
        lr_bad = (bd >= 0) & (lr_max_diff >= 0) & (abs(right_d - bd) > lr_max_diff)
        bad = flat | lr_bad  # branch-free: which pixels fail is data-dependent
        drow[xs] = np.float32(np.nan) if bad else drow[xs]
        crow_conf[xs] = np.float32(0.0) if bad else crow_conf[xs]


@nb.njit(cache=True, inline="always")
def _select_row(fins, codes, d_hi, d_lo, rcost, rdisp, best_d, uniqueness, subpixel, lr_max_diff, min_bits,
                drow, crow_conf):
    """Selection of one row from its final costs ``fins[W, D]`` (uint16) into ``drow``/``crow_conf``.

    The same results as the selection fused into :func:`_sgm4_second`; ``rcost``/``rdisp``
    are uint16 ``[W + D]`` and ``best_d`` int64 ``[W]`` scratch.
    """
    n_disp = _tag_disparities(d_hi, d_lo)
    w = fins.shape[0]
    rcost[:] = np.uint16(0xFFFF)
    for xs in range(w):
        fin = fins[np.uint64(xs)]
        base = w - 1 - xs
        best, bd16, second = _vector_select(fin, rcost[base:base + n_disp], rdisp[base:base + n_disp],
                                            min(xs, n_disp), d_hi, d_lo)
        bd, value, margin = _refine_tail(fin, best, bd16, second, xs, n_disp, uniqueness, subpixel)
        best_d[xs] = bd
        drow[xs] = value
        crow_conf[xs] = margin
    _row_checks(codes, best_d, rdisp, lr_max_diff, min_bits, drow, crow_conf)


@nb.njit(cache=True, inline="always")
def _first_half_sweep(part, h):
    """(rows, step, first row) of ``part``'s first sweep: 0 down the top ``(H + 1) // 2`` rows, 1 up the rest."""
    half = (h + 1) // 2
    return (half, 1, 0) if part == 0 else (h - half, -1, h - 1)


@nb.njit(cache=True)
def _group_paths(cl, cr, img, y_first, step, i0, rows, d_hi, d_lo, n_bits, p1, p2_lut, vs, rev, cost, prev, cur,
                 sums, agg, to_agg, streaming):
    """Costs and the first three paths of the ``rows`` rows ``y_first + step · (i0 + r)`` of a half-sweep.

    The rows' costs go into ``cost[r]`` and their left→right paths into ``sums[r]`` (the rows
    advance together, so that the independent recurrences overlap); then the right→left paths
    and the vertical path ``vs`` (row r reads what r - 1 wrote) are added: the three-path sums
    land in ``agg[y]`` (``to_agg``; non-temporal stores with ``streaming``) or back in
    ``sums[r]``. ``rev``, ``cost``, ``prev``, ``cur`` are scratch (see :func:`_sgm4_first`).
    """
    n_disp = _tag_disparities(d_hi, d_lo)
    w = img.shape[1]
    for r in range(rows):
        _cost_row_rev(cl, cr, y_first + step * (i0 + r), n_disp, n_bits, rev, cost[r])
        _reset_path(prev[r], n_disp)
        _reset_path(cur[r], n_disp)
    for xs in range(w):
        x = np.uint64(xs)
        for r in range(rows):
            y = np.uint64(y_first + step * (i0 + r))
            p2 = p2_lut[0] if xs == 0 else _p2_at(img, y, x, y, np.uint64(xs - 1), p2_lut)
            _vector_step_set(cost[r, x], prev[r], cur[r], sums[r, x], p1, p2, d_hi, d_lo)
        prev, cur = cur, prev
    for r in range(rows):
        _reset_path(prev[r], n_disp)
    for j in range(w):
        xs = w - 1 - j
        x = np.uint64(xs)
        for r in range(rows):
            i = i0 + r
            y = np.uint64(y_first + step * i)
            yp = np.uint64(y_first + step * (i - 1))
            p2 = p2_lut[0] if j == 0 else _p2_at(img, y, x, y, np.uint64(xs + 1), p2_lut)
            p2_v = p2_lut[0] if i == 0 else _p2_at(img, y, x, yp, x, p2_lut)
            if not to_agg:
                _vector_step_hv(cost[r, x], prev[r], cur[r], sums[r, x], vs[i % 2, x], vs[1 - i % 2, x], sums[r, x],
                                p1, p2, p2_v, d_hi, d_lo)
            elif streaming:
                _vector_step_hv_streaming(cost[r, x], prev[r], cur[r], sums[r, x], vs[i % 2, x], vs[1 - i % 2, x],
                                          agg[y, x], p1, p2, p2_v, d_hi, d_lo)
            else:
                _vector_step_hv(cost[r, x], prev[r], cur[r], sums[r, x], vs[i % 2, x], vs[1 - i % 2, x], agg[y, x],
                                p1, p2, p2_v, d_hi, d_lo)
        prev, cur = cur, prev


@nb.njit(cache=True)
def _sgm4_first(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state):
    """First half-sweep: rows top→middle (``part`` 0) or bottom→middle (1).

    Each group of ``_ROWS`` rows gets its costs (into a small buffer that stays in cache) and both
    horizontal paths (the rows advance together so that the independent recurrences overlap), then
    the vertical path of this part; ``agg`` receives the sum of the three paths.
    """
    n_disp = _tag_disparities(d_hi, d_lo)  # a compile-time constant: see sgm4_kernel
    h, w = img.shape
    n_rows, step, y_first = _first_half_sweep(part, h)
    rev = np.empty(w, np.uint64)
    hsum = np.empty((_ROWS, w, n_disp), np.uint16)
    cost = np.empty((_ROWS, w, n_disp), np.uint8)
    prev = np.empty((_ROWS, n_disp + 3), np.uint16)
    cur = np.empty((_ROWS, n_disp + 3), np.uint16)
    vs = state[part]
    streaming = n_disp % 16 == 0 and agg.ctypes.data % 32 == 0  # see _make_step_hv
    for x in range(w):
        _reset_path(vs[0, x], n_disp)
        _reset_path(vs[1, x], n_disp)
    for i0 in range(0, n_rows, _ROWS):
        _group_paths(cl, cr, img, y_first, step, i0, min(_ROWS, n_rows - i0), d_hi, d_lo, n_bits, p1, p2_lut, vs,
                     rev, cost, prev, cur, hsum, agg, True, streaming)
    if streaming:
        _store_fence()


@nb.njit(cache=True)
def _sgm4_second(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state, select, uniqueness, subpixel,
                 lr_max_diff, min_bits, disp, conf):
    """Second half-sweep: the vertical path of ``part`` goes on over the other half.

    Row by row (its costs computed again: cheaper than storing an ``[H, W, D]`` volume), each pixel's
    final costs (the three stored paths plus this one) are selected at once (``select``), or are
    written back into ``agg``.
    """
    n_disp = _tag_disparities(d_hi, d_lo)  # a compile-time constant: see sgm4_kernel
    h, w = img.shape
    half = (h + 1) // 2
    i_start = half if part == 0 else h - half  # steps this path has taken
    n_rows = h - half if part == 0 else half
    step = 1 if part == 0 else -1
    y_first = 0 if part == 0 else h - 1
    fin = np.empty(n_disp, np.uint16)
    rev = np.empty(w, np.uint64)
    crow = np.empty((w, n_disp), np.uint8)
    # right view's running minimum cost and its d, stored reversed (index W - 1 - x_right) so that each
    # left pixel lowers a contiguous run; the last D entries catch the d > x that do not exist
    rcost = np.empty(w + n_disp, np.uint16)
    rdisp = np.empty(w + n_disp, np.uint16)
    best_d = np.empty(w, np.int64)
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
                p2 = _p2_at(img, yu, x, yp, x, p2_lut)
                base = w - 1 - xs
                best, bd16, second = _vector_step_select(crow[x], vp[x], vc[x], agg[yu, x], fin,
                                                         rcost[base:base + n_disp], rdisp[base:base + n_disp],
                                                         p1, p2, min(xs, n_disp), d_hi, d_lo)
                bd, value, margin = _refine_tail(fin, best, bd16, second, xs, n_disp, uniqueness, subpixel)
                best_d[xs] = bd
                drow[xs] = value
                crow_conf[xs] = margin
            _row_checks(cl[y], best_d, rdisp, lr_max_diff, min_bits, drow, crow_conf)
        else:
            for xs in range(w):
                x = np.uint64(xs)
                p2 = _p2_at(img, yu, x, yp, x, p2_lut)
                _vector_step_sum(crow[x], vp[x], vc[x], agg[yu, x], agg[yu, x], p1, p2, d_hi, d_lo)


@nb.njit(parallel=True, cache=True)
def sgm4_kernel(cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state):
    """Costs and the 4-path SGM sums ``agg`` (uint16 ``[H, W, D]``), in two parallel regions of two parts.

    Part 0 sweeps down from the top row, part 1 up from the bottom row. First each
    computes, for its half of the rows, the costs (row by row, never stored whole),
    both horizontal paths and its vertical path, and stores their sum in ``agg``.
    Then each carries its vertical path on through the other half, where the sum of
    the first part is waiting, and so holds the final costs of every row there:
    :func:`match4_kernel` selects them at once, this kernel writes them back into
    ``agg``. ``state`` is uint16 ``[2, 2, W, D + 3]``: previous/current vertical path
    costs of each part. The two parts have equal work, so two threads split it evenly.

    ``d_hi, d_lo = disparity_tag(D)`` give the number of disparities as the lengths of
    two tuples, which are part of their types: every D gets its own compiled kernel
    whose d loops have constant trip counts (fully unrolled, no remainder handling;
    the H-path step measured 25 % faster than with a run-time D). Two short tuples
    because a parallel region takes tuples of at most 100 elements. The first call
    with a new D compiles (seconds; cached on disk afterwards).
    """
    no_output = np.empty((0, 0), np.float32)
    for part in nb.prange(2):
        _sgm4_first(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state)
    for part in nb.prange(2):
        _sgm4_second(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, agg, state, False, 0.0, False, -1, 0,
                     no_output, no_output)


@nb.njit(cache=True)
def _sgm3_part(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, state, select, uniqueness, subpixel,
               lr_max_diff, min_bits, agg, disp, conf):
    """3-path SGM of the top half of the rows (``part`` 0, vertical path downwards) or the bottom half (1, upwards).

    Each group of ``_ROWS`` rows gets its costs, both horizontal paths (the rows advance together) and
    the vertical path, summed in a small row buffer that stays in cache; each row is then selected
    (``select``) or copied into ``agg``. Nothing of size ``[H, W, D]`` is touched.
    """
    n_disp = _tag_disparities(d_hi, d_lo)  # a compile-time constant: see sgm4_kernel
    h, w = img.shape
    n_rows, step, y_first = _first_half_sweep(part, h)
    rev = np.empty(w, np.uint64)
    fins = np.empty((_ROWS, w, n_disp), np.uint16)
    cost = np.empty((_ROWS, w, n_disp), np.uint8)
    prev = np.empty((_ROWS, n_disp + 3), np.uint16)
    cur = np.empty((_ROWS, n_disp + 3), np.uint16)
    rcost = np.empty(w + n_disp, np.uint16)
    rdisp = np.empty(w + n_disp, np.uint16)
    best_d = np.empty(w, np.int64)
    vs = state[part]
    for x in range(w):
        _reset_path(vs[0, x], n_disp)
        _reset_path(vs[1, x], n_disp)
    for i0 in range(0, n_rows, _ROWS):
        rows = min(_ROWS, n_rows - i0)
        _group_paths(cl, cr, img, y_first, step, i0, rows, d_hi, d_lo, n_bits, p1, p2_lut, vs, rev, cost, prev, cur,
                     fins, fins, False, False)
        for r in range(rows):
            y = y_first + step * (i0 + r)
            if select:
                _select_row(fins[r], cl[y], d_hi, d_lo, rcost, rdisp, best_d, uniqueness, subpixel, lr_max_diff,
                            min_bits, disp[y], conf[y])
            else:
                agg[y] = fins[r]


@nb.njit(parallel=True, cache=True)
def sgm3_kernel(cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, state, agg):
    """Costs and the 3-path SGM sums ``agg`` (uint16 ``[H, W, D]``) in one sweep of two parallel parts.

    The paths are left→right, right→left and the vertical path from the nearer image
    border: downwards over the top half of the rows (part 0), upwards over the bottom
    half (part 1), so the two parts are independent and equal (no stripe seams to
    warm up, the same result on any number of threads). :func:`match3_kernel` selects
    each row's sums at once instead of storing them. Arguments as :func:`sgm4_kernel`.
    """
    no_output = np.empty((0, 0), np.float32)
    for part in nb.prange(2):
        _sgm3_part(part, cl, cr, img, d_hi, d_lo, n_bits, p1, p2_lut, state, False, 0.0, False, -1, 0, agg,
                   no_output, no_output)


@nb.njit(parallel=True, cache=True)
def match3_kernel(pair, win_h, win_w, use_mean, codes, d_hi, d_lo, n_bits, p1, p2_lut, state, uniqueness, subpixel,
                  lr_max_diff, min_bits, speckle_window, speckle_range, parent, size, disp, conf):
    """The whole 3-path census matcher of one uint8 pair ``pair[2, H, W]`` in one parallel region.

    Each of the two parts (the top ``(H + 1) // 2`` rows and the rest) makes the
    census codes of its rows (``codes[2, H, W]``: left, right), runs
    :func:`_sgm3_part` with the selection and the speckle flood fill of its rows:
    nothing in one part reads what the other writes, so they run without a barrier
    (on a shared machine every parallel region is a chance to wait for a descheduled
    thread). The regions that meet at the seam are joined afterwards.
    ``speckle_window`` 0 disables the filter; other arguments as :func:`sgm3_kernel`,
    :func:`census_kernel` and :func:`speckle_kernel`.
    """
    h = pair.shape[1]
    half = (h + 1) // 2
    reach = np.zeros(2, np.int64)
    no_agg = np.empty((0, 0, 0), np.uint16)
    for part in nb.prange(2):
        y_lo = 0 if part == 0 else half
        y_hi = half if part == 0 else h
        _census_rows(pair[0], y_lo, y_hi, win_h, win_w, use_mean, codes[0])
        _census_rows(pair[1], y_lo, y_hi, win_h, win_w, use_mean, codes[1])
        _sgm3_part(part, codes[0], codes[1], pair[0], d_hi, d_lo, n_bits, p1, p2_lut, state, True, uniqueness,
                   subpixel, lr_max_diff, min_bits, no_agg, disp, conf)
        if speckle_window > 0:
            reach[part] = _speckle_part(part, half, disp, conf, speckle_window, speckle_range, parent, size)[1]
    if speckle_window > 0:
        _speckle_join(half, disp, conf, speckle_window, speckle_range, parent, size, reach[0], reach[1])


@nb.njit(parallel=True, cache=True)
def match4_kernel(pair, win_h, win_w, use_mean, codes, d_hi, d_lo, n_bits, p1, p2_lut, agg, state, uniqueness,
                  subpixel, lr_max_diff, min_bits, speckle_window, speckle_range, parent, size, disp, conf):
    """The whole 4-path census matcher of one uint8 pair ``pair[2, H, W]`` in two parallel regions.

    Region 1: each part makes the census codes of its half of the rows and runs
    :func:`_sgm4_first`. Region 2: :func:`_sgm4_second` with the selection, then the
    speckle labelling of the half it selected (part 0 sweeps down into the bottom
    half). The seam regions are joined afterwards. Arguments as :func:`match3_kernel`
    and :func:`sgm4_kernel`.
    """
    h = pair.shape[1]
    half = (h + 1) // 2
    reach = np.zeros(2, np.int64)
    for part in nb.prange(2):
        y_lo = 0 if part == 0 else half
        y_hi = half if part == 0 else h
        _census_rows(pair[0], y_lo, y_hi, win_h, win_w, use_mean, codes[0])
        _census_rows(pair[1], y_lo, y_hi, win_h, win_w, use_mean, codes[1])
        _sgm4_first(part, codes[0], codes[1], pair[0], d_hi, d_lo, n_bits, p1, p2_lut, agg, state)
    for part in nb.prange(2):
        _sgm4_second(part, codes[0], codes[1], pair[0], d_hi, d_lo, n_bits, p1, p2_lut, agg, state, True,
                     uniqueness, subpixel, lr_max_diff, min_bits, disp, conf)
        if speckle_window > 0:  # part 0 has selected the bottom rows, part 1 the top rows
            reach[1 - part] = _speckle_part(1 - part, half, disp, conf, speckle_window, speckle_range, parent,
                                            size)[1]
    if speckle_window > 0:
        _speckle_join(half, disp, conf, speckle_window, speckle_range, parent, size, reach[0], reach[1])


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


_SEAM = np.int32(1 << 30)  # flag bit of a region size: the region reaches the seam row between the two parts


@nb.njit(cache=True, inline="always")
def _find(parent, i):
    """Root of pixel i in the union-find forest ``parent`` (flat int32), halving the path on the way."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@nb.njit(cache=True, inline="always")
def _close(a, b, max_diff):
    return abs(np.float64(a) - np.float64(b)) <= np.float64(max_diff)


@nb.njit(cache=True)
def _speckle_part(part, mid, disp, conf, max_size, max_diff, parent, size):
    """Regions of the top rows ``[0, mid)`` (``part`` 0) or the bottom rows ``[mid, H)`` (1), union-find in 3 scans.

    Scan 1 joins every valid pixel with its left and upper neighbour when they are close
    (a region's root is its first pixel in raster order); scan 2 points every pixel at its
    root and counts the region sizes (``size[root]``, with the ``_SEAM`` bit for a region on
    the seam row); scan 3 removes the small regions off the seam (a branch per pixel, not a
    flood fill's four unpredictable ones). Returns (pixels removed, how far from the seam
    row the small seam regions reach, in rows).
    """
    h, w = disp.shape
    y_lo = 0 if part == 0 else mid
    y_hi = mid if part == 0 else h
    seam_y = (mid - 1 if mid < h else -1) if part == 0 else mid  # one part only (H = 1): no seam
    for y in range(y_lo, y_hi):
        row = disp[y]
        for x in range(w):
            i = y * w + x
            v = row[x]
            if np.isnan(v):
                parent[i] = -1
                continue
            parent[i] = i
            size[i] = 0
            if x > 0 and parent[i - 1] >= 0 and _close(v, row[x - 1], max_diff):
                parent[i] = _find(parent, i - 1)
            if y > y_lo and parent[i - w] >= 0 and _close(v, disp[y - 1, x], max_diff):
                a = _find(parent, i)
                b = _find(parent, i - w)
                parent[max(a, b)] = min(a, b)
    for y in range(y_lo, y_hi):
        for x in range(w):
            i = y * w + x
            if parent[i] < 0:
                continue
            r = _find(parent, i)
            parent[i] = r
            size[r] += 1
            if y == seam_y:
                size[r] |= _SEAM
    removed = 0
    reach = 0
    for y in range(y_lo, y_hi):
        for x in range(w):
            i = y * w + x
            if parent[i] < 0:
                continue
            n = size[parent[i]]
            if n < max_size:  # small and off the seam (the flag makes n large)
                disp[y, x] = np.nan
                conf[y, x] = 0.0
                removed += 1
            elif (n & _SEAM) and (n & (_SEAM - 1)) < max_size:
                reach = max(reach, abs(y - seam_y))
    return removed, reach


@nb.njit(cache=True)
def _speckle_join(mid, disp, conf, max_size, max_diff, parent, size, reach_up, reach_down):
    """Join the regions of both parts across the seam and remove those still small; returns pixels removed.

    Only the rows within reach of small seam regions (``reach_up`` rows above row
    ``mid - 1``, ``reach_down`` below row ``mid``) are scanned again.
    """
    h, w = disp.shape
    if mid <= 0 or mid >= h:
        return 0
    for x in range(w):
        a = (mid - 1) * w + x
        b = mid * w + x
        if parent[a] >= 0 and parent[b] >= 0 and _close(disp[mid - 1, x], disp[mid, x], max_diff):
            ra = _find(parent, a)
            rb = _find(parent, b)
            if ra != rb:
                lo, hi = min(ra, rb), max(ra, rb)
                parent[hi] = lo
                size[lo] = ((size[lo] & (_SEAM - 1)) + (size[hi] & (_SEAM - 1))) | _SEAM
    removed = 0
    for y in range(max(mid - 1 - reach_up, 0), min(mid + reach_down + 1, h)):
        for x in range(w):
            i = y * w + x
            if parent[i] < 0:
                continue
            n = size[_find(parent, i)]
            if (n & _SEAM) and (n & (_SEAM - 1)) < max_size:
                disp[y, x] = np.nan
                conf[y, x] = 0.0
                removed += 1
    return removed


@nb.njit(parallel=True, cache=True)
def speckle_kernel(disp, conf, max_size, max_diff, parent, size):
    """Set to NaN (and ``conf`` to 0) the 4-connected regions (|Δd| ≤ ``max_diff``) smaller than ``max_size``.

    The top ``(H + 1) // 2`` rows and the rest are labelled in parallel (union-find,
    :func:`_speckle_part`); the regions that meet at the seam between them are then
    joined and removed when their joined size is too small. ``parent`` and ``size`` are
    int32 ``[H·W]`` scratch buffers. Returns the number of pixels removed.
    """
    h = disp.shape[0]
    mid = (h + 1) // 2
    counts = np.zeros((2, 2), np.int64)  # (removed, reach) per part
    for part in nb.prange(2):
        removed, reach = _speckle_part(part, mid, disp, conf, max_size, max_diff, parent, size)
        counts[part, 0] = removed
        counts[part, 1] = reach
    return counts[0, 0] + counts[1, 0] + _speckle_join(mid, disp, conf, max_size, max_diff, parent, size,
                                                       counts[0, 1], counts[1, 1])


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
@intrinsic
def _fma(typingctx, a, b, c):
    """``a·b + c`` with a single rounding (LLVM ``fma``; a libm call where the CPU has no FMA unit)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()] * 3)
        return builder.call(cgutils.get_or_insert_function(builder.module, fnty, "llvm.fma.f64"), args)

    return sig, codegen


@nb.njit(inline="always")
def _mod_period(t, period, inv_period):
    """``t % period`` (float64, Python / NumPy semantics) bit for bit, without libm's slow ``fmod``.

    For t >= 0 the remainder ``t − n·period`` of the true quotient n is exactly representable, so one
    fused multiply-add gives it exactly; n from ``floor(t / period)`` is corrected where it is one off.
    Negative t take the operator.
    """
    if t < 0.0:
        return t % period
    n = np.floor(t * inv_period)
    r = _fma(-n, period, t)
    if r < 0.0:
        r = _fma(-(n - 1.0), period, t)
    elif r >= period:
        r = _fma(-(n + 1.0), period, t)
    return r


@nb.njit(inline="always")
def _mod_two_pi(theta, two_pi):
    """``theta % two_pi`` bit for bit: within one turn of [0, 2π) the remainder is one exact step."""
    if 0.0 <= theta < two_pi:
        return theta
    if -two_pi < theta < 0.0:
        return theta + two_pi  # fmod is theta itself; the sign fix adds the divisor (one rounding, as here)
    if two_pi <= theta < 2.0 * two_pi:
        return theta - two_pi  # exact (Sterbenz), as fmod
    return theta % two_pi


@nb.njit(parallel=True, cache=True)
def edge_phase_histogram(t_us, p, period_us, phase, bins, chunks=1):
    """Counts ``[bins]`` of each event's phase relative to its edge, θ = 2π·(t mod T)/T − phase − π·(1 − p), mod 2π.

    ON events are compared with the rising edge (0), OFF events with the falling one (π); the same
    float64 values as the NumPy form in ``_pattern._edge_phase`` (its two remainders computed exactly
    without ``fmod``: :func:`_mod_period`, :func:`_mod_two_pi`). The events are split into ``chunks``
    contiguous parts (at least 1), run in parallel, each with its own counts (integers: the sum is
    exact, whatever ``chunks``).
    """
    two_pi = 2.0 * np.pi
    per_bin = bins / two_pi
    inv_period = 1.0 / period_us
    n = t_us.shape[0]
    chunks = max(1, min(chunks, n))
    partial = np.zeros((chunks, bins))
    for c in nb.prange(chunks):
        for i in range(c * n // chunks, (c + 1) * n // chunks):
            remainder = _mod_period(np.float64(t_us[i]), period_us, inv_period)
            theta = two_pi * (remainder / period_us) - phase - np.pi * (1.0 - np.float64(p[i]))
            theta = _mod_two_pi(theta, two_pi)
            partial[c, min(np.int64(theta * per_bin), bins - 1)] += 1.0
    return partial.sum(axis=0)


_LOCK_IN_BLOCK_US = 1024  # µs per block of lock_in_kernel's two-level phase table


@nb.njit(parallel=True, cache=True)
def lock_in_kernel(t_us, p, period_us, chunks=1):
    """``Σ s_k·cos θ_k`` and ``Σ s_k·sin θ_k`` with θ = 2π·(t mod T)/T and s = ±1 (ON/OFF).

    Exact without a cosine per event: with t = t_min + 1024·b + r, e^{iθ} = e^{iω(t_min + 1024·b)}·e^{iωr}.
    Each event adds its table entry e^{iωr} (r < 1024 µs) to its block b; the blocks are then rotated
    by their own phase and summed (float64 throughout: 1e-12 relative to the per-event cosines). Time-sorted
    events are split into ``chunks`` parts at block boundaries, run in parallel: each block is still summed
    by one thread in event order, so the result is the same bit for bit whatever ``chunks``.
    """
    n = t_us.shape[0]
    if n == 0:
        return 0.0, 0.0
    scale = 2.0 * np.pi / period_us
    t_min = t_us[0]
    t_max = t_us[0]
    ordered = True
    for i in range(n):
        t_min = min(t_min, t_us[i])
        t_max = max(t_max, t_us[i])
        if i > 0 and t_us[i] < t_us[i - 1]:
            ordered = False
    block = _LOCK_IN_BLOCK_US
    cos_r = np.empty(block)
    sin_r = np.empty(block)
    for r in range(block):
        theta = (np.float64(r) % period_us) * scale
        cos_r[r] = np.cos(theta)
        sin_r[r] = np.sin(theta)
    blocks = (t_max - t_min) // block + 1
    re_b = np.zeros(blocks)
    im_b = np.zeros(blocks)
    parts = max(1, min(chunks, n)) if ordered else 1
    bounds = np.empty(parts + 1, np.int64)
    bounds[0] = 0
    bounds[parts] = n
    for c in range(1, parts):  # move each split forward to the first event of a new block
        i = max(c * n // parts, bounds[c - 1])
        while 0 < i < n and (t_us[i] - t_min) // block == (t_us[i - 1] - t_min) // block:
            i += 1
        bounds[c] = i
    for c in nb.prange(parts):
        for i in range(bounds[c], bounds[c + 1]):
            dt = t_us[i] - t_min
            b = dt // block
            r = dt - b * block
            if p[i]:
                re_b[b] += cos_r[r]
                im_b[b] += sin_r[r]
            else:
                re_b[b] -= cos_r[r]
                im_b[b] -= sin_r[r]
    re = 0.0
    im = 0.0
    for b in range(blocks):
        start = t_min + b * block
        theta = (np.float64(start) % period_us) * scale
        c, s = np.cos(theta), np.sin(theta)
        re += re_b[b] * c - im_b[b] * s
        im += re_b[b] * s + im_b[b] * c
    return re, im
