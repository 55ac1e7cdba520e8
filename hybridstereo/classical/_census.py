"""Census transform + semi-global matching in Numba (the fast classical matcher)."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from .._errors import ShapeError
from . import _kernels as K
from ._inputs import ClassicalError, bins_as_uint8, check_choice, check_float, check_int, pair_as_uint8
from ._matcher import StereoMatcher

WINDOWS = {"5x5": (5, 5), "7x7": (7, 7), "9x7": (7, 9)}  # name "WxH" -> (win_h, win_w)


def _window_shape(window: str) -> tuple[int, int]:
    check_choice("window", window, WINDOWS)
    return WINDOWS[window]


def census_transform(img, *, window: str = "9x7", reference: str = "mean") -> np.ndarray:
    """Census transform of a uint8 image into 64-bit codes.

    Parameters
    ----------
    img : ndarray, shape (H, W), uint8
    window : {"5x5", "7x7", "9x7"}
        Window width x height (9x7: 9 columns, 7 rows, 62 bits).
    reference : {"mean", "center"}
        A neighbour's bit is 1 when it is brighter than the window mean (``"mean"``,
        the modified census; robust for sparse event images whose centre pixel is
        often empty) or than the centre pixel (``"center"``, the classic census).
        The border is replicated.

    Returns
    -------
    codes : ndarray, shape (H, W), uint64
        Bits in row-major window order, centre skipped, least significant bit last.
    """
    win_h, win_w = _window_shape(window)
    check_choice("reference", reference, ("mean", "center"))
    arr = np.asarray(img)
    if arr.ndim != 2 or arr.dtype != np.uint8:
        raise ShapeError(f"img: expected a uint8 array [H, W], found {arr.dtype} with shape {arr.shape}")
    out = np.empty((1,) + arr.shape, dtype=np.uint64)
    K.census_kernel(np.ascontiguousarray(arr)[None], win_h, win_w, reference == "mean", out)
    return out[0]


def hamming_cost_volume(codes_left, codes_right, *, max_disp: int, n_bits: int) -> np.ndarray:
    """Matching costs ``cost[y, x, d] = popcount(L[y, x] xor R[y, x - d])``.

    Parameters
    ----------
    codes_left, codes_right : ndarray, shape (H, W), uint64
    max_disp : int
        Number of disparities D (0 … D - 1).
    n_bits : int
        Cost given where ``x - d < 0`` (the code length).

    Returns
    -------
    cost : ndarray, shape (H, W, D), uint8
    """
    cl = np.ascontiguousarray(codes_left, dtype=np.uint64)
    cr = np.ascontiguousarray(codes_right, dtype=np.uint64)
    if cl.ndim != 2 or cl.shape != cr.shape:
        raise ShapeError(f"codes_right: expected shape {cl.shape} like codes_left, found {cr.shape}")
    d = check_int("max_disp", max_disp, minimum=1, maximum=255)
    out = np.empty(cl.shape + (d,), dtype=np.uint8)
    K.cost_volume_kernel(cl, cr, d, check_int("n_bits", n_bits, minimum=0, maximum=64), out)
    return out


def _aligned_empty(shape: tuple[int, ...], align: int = 64) -> np.ndarray:
    """uint16 array of ``shape`` starting on an ``align``-byte boundary (the 4-path kernel then
    writes its sums with non-temporal stores, see ``_kernels._make_step_hv``)."""
    n = int(np.prod(shape))
    raw = np.empty(n + align // 2, np.uint16)
    start = (-raw.ctypes.data % align) // 2
    return raw[start:start + n].reshape(shape)


@dataclass(frozen=True)
class CensusSettings:
    """Settings of the census SGM matcher.

    Attributes
    ----------
    max_disp : int
        Number of disparities D searched (0 … D - 1 px), 2–255.
    window, reference
        Census window and reference, see :func:`census_transform`.
    paths : {3, 4, 8}
        SGM paths. 3: left→right, right→left and one vertical path from the nearer
        image border (down over the top half of the rows, up over the bottom half);
        one sweep with the selection fused in, nothing of size ``[H, W, D]`` stored
        (fastest; the path set of OpenCV's SGBM_3WAY). 4: both horizontal and both
        vertical paths (two sweeps). 8: plus the diagonals (slowest).
    P1, P2 : int
        Penalties (Hamming-bit units) for a ±1 px disparity change and for a larger
        jump between neighbours on a path. ``P2 <= 4000`` keeps the uint16 sum exact.
    p2_gradient : float
        Edge-aware P2: ``P2_eff = max(P1 + 1, P2 / (1 + |ΔI| / p2_gradient))`` with ΔI
        the 8-bit intensity step along the path, so depth may jump at image edges.
        0 disables the adaptation (constant P2).
    uniqueness : float
        In [0, 1): a pixel is kept when ``1 - best/second > uniqueness`` (second best
        cost outside best ± 1 px). 0 keeps every pixel with a unique minimum.
    lr_max_diff : int
        Largest |d_left - d_right| (px) accepted by the left-right check; -1 disables it.
    subpixel : bool
        Parabola fit through the aggregated costs at d - 1, d, d + 1.
    speckle_window : int
        Regions (4-connected, |Δd| <= ``speckle_range``) smaller than this many
        pixels are removed; 0 disables the filter.
    speckle_range : float
        Largest disparity step (px) inside one speckle region.
    min_texture_bits : int
        Pixels whose left census code has fewer set bits are left without an answer
        (a flat window carries no evidence; with the mean reference a window is flat
        exactly when its code is 0). 0 disables the check.
    """

    max_disp: int = 64
    window: str = "9x7"
    reference: str = "mean"
    paths: int = 4
    P1: int = 7
    P2: int = 84
    p2_gradient: float = 0.0
    uniqueness: float = 0.2
    lr_max_diff: int = 1
    subpixel: bool = True
    speckle_window: int = 100
    speckle_range: float = 2.0
    min_texture_bits: int = 1

    def __post_init__(self):
        check_int("max_disp", self.max_disp, minimum=2, maximum=255)
        _window_shape(self.window)
        check_choice("reference", self.reference, ("mean", "center"))
        check_choice("paths", self.paths, (3, 4, 8))
        check_int("P1", self.P1, minimum=0, maximum=1000)
        check_int("P2", self.P2, minimum=self.P1, maximum=4000)
        check_float("p2_gradient", self.p2_gradient, minimum=0.0)
        check_float("uniqueness", self.uniqueness, minimum=0.0, maximum=0.999)
        check_int("lr_max_diff", self.lr_max_diff, minimum=-1)
        if not isinstance(self.subpixel, (bool, np.bool_)):
            raise ClassicalError(f"subpixel: expected a bool, found {self.subpixel!r}")
        check_int("speckle_window", self.speckle_window, minimum=0)
        check_float("speckle_range", self.speckle_range, minimum=0.0)
        check_int("min_texture_bits", self.min_texture_bits, minimum=0, maximum=self.n_bits)

    @property
    def n_bits(self) -> int:
        """Code length in bits (window area minus the centre)."""
        h, w = WINDOWS[self.window]
        return h * w - 1

    def p2_table(self) -> np.ndarray:
        """P2 for each 8-bit intensity step 0…255, int32 ``[256]``."""
        steps = np.arange(256, dtype=np.float64)
        if self.p2_gradient == 0:
            return np.full(256, self.P2, dtype=np.int32)
        p2 = np.rint(self.P2 / (1.0 + steps / self.p2_gradient))
        return np.maximum(p2, self.P1 + 1).astype(np.int32)


class CensusMatcher(StereoMatcher):
    """Census SGM matcher that keeps its buffers between calls (one image size at a time).

    ``CensusMatcher(settings).compute(left, right)`` (or ``CensusMatcher.create(max_disp=64,
    paths=3).compute(left, right)``; the interface of :class:`StereoMatcher`) runs census → Hamming costs → SGM
    over 3, 4 or 8 paths → WTA with uniqueness, left-right check and sub-pixel
    refinement → speckle removal. With 3 or 4 paths all of it is one kernel
    (:func:`._kernels.match3_kernel`: one sweep, one parallel region;
    :func:`._kernels.match4_kernel`: a downward and an upward sweep, two regions),
    two threads, costs computed row by row, selection fused with the last path.
    These kernels are compiled for each number of disparities (constant d loops), so
    the first matcher with a new ``max_disp`` spends some seconds compiling (cached
    on disk).

    Parameters
    ----------
    settings : CensusSettings, optional
    """

    settings_type = CensusSettings

    def __init__(self, settings: CensusSettings | None = None):
        super().__init__(settings)
        settings = self.settings
        self._shape = None
        self._p2 = settings.p2_table()
        self._d_tag = K.disparity_tag(settings.max_disp)  # D as a type: constant d loops in the 3/4-path kernels
        if settings.p2_gradient == 0:
            self._p2 = self._p2[:1].copy()  # constant P2: the kernels then skip the intensity lookups

    def _buffers(self, shape: tuple[int, int]) -> None:
        if self._shape == shape:
            return
        h, w = shape
        d = self.settings.max_disp
        self._pair = np.empty((2, h, w), np.uint8)
        self._codes = np.empty((2, h, w), np.uint64)  # left, right
        self._codes_l, self._codes_r = self._codes
        paths = self.settings.paths
        self._agg = _aligned_empty((h, w, d) if paths != 3 else (0, 0, 0))  # 3 paths: made by aggregate()
        if paths in (3, 4):  # costs are computed row by row inside the kernels
            self._paths = np.empty((2, 2, w, d + 3), np.uint16)
        else:
            self._cost = np.empty((h, w, d), np.uint8)
            self._paths = np.empty((2, 3, w, d + 3), np.uint16)
            self._right_key = np.empty((1, h, w), np.uint32)
            self._best_d = np.empty((h, w), np.int16)
        self._parent = np.empty(h * w, np.int32)  # speckle filter: union-find forest and region sizes
        self._size = np.empty(h * w, np.int32)
        self._shape = shape

    def _census(self, left, right) -> None:
        s = self.settings
        h, w = _window_shape(s.window)
        use_mean = s.reference == "mean"
        self._pair[0] = left
        self._pair[1] = right
        K.census_kernel(self._pair, h, w, use_mean, self._codes)

    def _sgm4(self, left) -> None:
        s = self.settings
        K.sgm4_kernel(self._codes_l, self._codes_r, left, *self._d_tag, s.n_bits, s.P1, self._p2, self._agg,
                      self._paths)

    def _sgm3(self, left) -> None:
        s = self.settings
        K.sgm3_kernel(self._codes_l, self._codes_r, left, *self._d_tag, s.n_bits, s.P1, self._p2, self._paths,
                      self._agg)

    def _match(self, left, right, disp, conf) -> None:
        """The fused 3- or 4-path matcher: census, SGM, selection, checks and speckle filter in one kernel."""
        s = self.settings
        win_h, win_w = _window_shape(s.window)
        self._pair[0] = left
        self._pair[1] = right
        head = (self._pair, win_h, win_w, s.reference == "mean", self._codes, *self._d_tag, s.n_bits, s.P1, self._p2)
        tail = (s.uniqueness, s.subpixel, s.lr_max_diff, s.min_texture_bits, s.speckle_window,
                np.float32(s.speckle_range), self._parent, self._size, disp, conf)
        if s.paths == 3:
            K.match3_kernel(*head, self._paths, *tail)
        else:
            K.match4_kernel(*head, self._agg, self._paths, *tail)

    def _sgm8(self, left) -> None:
        s = self.settings
        K.horizontal_pass_kernel(self._codes_l, self._codes_r, left, s.max_disp, s.n_bits, s.P1, self._p2,
                                 self._cost, self._agg)
        K.diagonal_pass_kernel(left, s.max_disp, s.P1, self._p2, self._cost, self._agg, self._paths)

    def aggregate(self, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        """Aggregated SGM costs of one uint8 pair (a view of the internal buffer).

        Returns
        -------
        agg : ndarray, shape (H, W, D), uint16
            Overwritten by the next call; copy it to keep it.
        """
        left, right = pair_as_uint8(left, right)
        self._buffers(left.shape)
        self._census(left, right)
        if self.settings.paths == 3:
            if self._agg.shape != left.shape + (self.settings.max_disp,):
                self._agg = _aligned_empty(left.shape + (self.settings.max_disp,))
            self._sgm3(left)
        elif self.settings.paths == 4:
            self._sgm4(left)
        else:
            self._sgm8(left)
        return self._agg

    def _compute(self, left, right, with_confidence):
        """Disparity and the uniqueness-margin confidence (``1 - best/second`` of the aggregated costs,
        in [0, 1], 0 where NaN) of one uint8 pair; NaN where rejected (flat window, uniqueness, LR check,
        speckle, or the left border where fewer than 2 disparities exist)."""
        s = self.settings
        self._buffers(left.shape)
        h, w = left.shape
        disp = np.empty((h, w), np.float32)
        conf = np.empty((h, w), np.float32)
        if s.paths in (3, 4):  # census, SGM with the selection and checks fused, speckle: one kernel
            self._match(left, right, disp, conf)
            return disp, conf
        self._census(left, right)
        self._sgm8(left)
        K.select_kernel(self._agg, s.uniqueness, s.subpixel, disp, conf, self._best_d, self._right_key)
        if s.lr_max_diff >= 0:
            K.lr_check_kernel(disp, conf, self._best_d, self._right_key, s.lr_max_diff)
        if s.min_texture_bits > 0:
            flat = np.bitwise_count(self._codes_l) < s.min_texture_bits
            disp[flat] = np.nan
            conf[flat] = 0.0
        if s.speckle_window > 0:
            K.speckle_kernel(disp, conf, s.speckle_window, np.float32(s.speckle_range), self._parent, self._size)
        return disp, conf


_MATCHERS = threading.local()  # per thread: the matchers of the last few settings, their buffers reused
_MATCHERS_KEPT = 4


def _cached_matcher(settings: CensusSettings) -> CensusMatcher:
    """A matcher for ``settings`` whose buffers survive between :func:`census_sgm` calls of this thread.

    Fresh buffers cost page faults on every call (measured at D = 64, 2 threads: 7.2 vs 5.5 ms per
    pair with the 3-path matcher); one matcher per thread keeps concurrent calls apart.
    """
    cache = getattr(_MATCHERS, "by_settings", None)
    if cache is None:
        cache = _MATCHERS.by_settings = {}
    matcher = cache.pop(settings, None)
    if matcher is None:
        matcher = CensusMatcher(settings)
    cache[settings] = matcher  # most recently used last
    while len(cache) > _MATCHERS_KEPT:
        del cache[next(iter(cache))]
    return matcher


def census_sgm(left_bins, right_bins, *, max_disp: int = 64, window: str = "9x7", reference: str = "mean",
               paths: int = 4, P1: int = 7, P2: int = 84, p2_gradient: float = 0.0, uniqueness: float = 0.2,
               lr_max_diff: int = 1, subpixel: bool = True, speckle_window: int = 100, speckle_range: float = 2.0,
               min_texture_bits: int = 1, return_confidence: bool = False, times_us=None, window_us=None,
               representation: str = "count"):
    """Census SGM disparity of single-channel bins or event streams.

    Parameters
    ----------
    left_bins, right_bins : ndarray, shape (H, W), (1, H, W) or (N, 1, H, W), or EventStream
        Rectified single-channel bins (the axis before H, W is channels: a 2-channel
        count image or an [H, W, 3] picture raises ShapeError; uint8, or any numeric
        dtype normalised per frame by :func:`hybridstereo.representations.normalize_to_uint8`),
        or event streams binned at ``times_us`` over ``window_us`` (see ``representation``).
    max_disp, window, reference, paths, P1, P2, p2_gradient, uniqueness, lr_max_diff, subpixel,
    speckle_window, speckle_range, min_texture_bits
        See :class:`CensusSettings`.
    return_confidence : bool
        Also return the per-pixel confidence (uniqueness margin, 0 where NaN).
    times_us : int or array_like of int, optional
        Bin end times in µs (streams only).
    window_us : int, optional
        Bin length in µs (streams only).
    representation : {"count", "binary", "time_surface"}
        Single-channel image made from streams.

    Returns
    -------
    disparity : ndarray, shape (H, W) or (N, H, W), float32
        NaN where there is no answer; ``(N, H, W)`` for ``[N, 1, H, W]`` inputs or a 1-D ``times_us``.
    confidence : ndarray, same shape, float32
        Only with ``return_confidence``.

    Notes
    -----
    Each thread keeps the :class:`CensusMatcher` (and its buffers, ~14 MB at 346×260 with
    D = 64 and 4 paths) of its last 4 settings, so that calls bin after bin do not pay for fresh
    memory; hold a :class:`CensusMatcher` yourself to control that memory.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> left = (rng.random((40, 80)) * 255).astype(np.uint8)
    >>> right = np.roll(left, -6, axis=1)      # right sees x - 6
    >>> d = census_sgm(left, right, max_disp=16)
    >>> float(np.nanmedian(d[:, 20:70]))
    6.0
    """
    settings = CensusSettings(max_disp=max_disp, window=window, reference=reference, paths=paths, P1=P1, P2=P2,
                              p2_gradient=p2_gradient, uniqueness=uniqueness, lr_max_diff=lr_max_diff,
                              subpixel=subpixel, speckle_window=speckle_window, speckle_range=speckle_range,
                              min_texture_bits=min_texture_bits)
    left8, right8, batched = bins_as_uint8(left_bins, right_bins, times_us=times_us, window_us=window_us,
                                           representation=representation)
    matcher = _cached_matcher(settings)
    disps, confs = [], []
    for a, b in zip(left8, right8):
        d, c = matcher._compute(a, b, True)
        disps.append(d)
        confs.append(c)
    disp, conf = np.stack(disps), np.stack(confs)
    if not batched:
        disp, conf = disp[0], conf[0]
    return (disp, conf) if return_confidence else disp
