"""OpenCV StereoSGBM adapter: float32 px disparity with NaN invalid (DESIGN §2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._inputs import ClassicalError, bins_as_uint8, check_choice, check_int
from ._matcher import StereoMatcher

MODES = ("sgbm", "3way", "hh", "hh4")


def _cv2():
    import cv2

    return cv2


def _mode_flag(mode: str) -> int:
    cv2 = _cv2()
    return {"sgbm": cv2.StereoSGBM_MODE_SGBM, "3way": cv2.StereoSGBM_MODE_SGBM_3WAY,
            "hh": cv2.StereoSGBM_MODE_HH, "hh4": cv2.StereoSGBM_MODE_HH4}[mode]


@dataclass(frozen=True)
class SGBMSettings:
    """Settings of OpenCV's StereoSGBM as used by :func:`sgm`.

    Attributes
    ----------
    max_disp : int
        Disparities 0 … max_disp - 1 px are searched (OpenCV's ``numDisparities`` is
        max_disp rounded up to a multiple of 16; answers ≥ max_disp become NaN).
    mode : {"sgbm", "3way", "hh", "hh4"}
        ``"sgbm"``: 5 paths, single pass (OpenCV default). ``"3way"``: 3 paths, fastest,
        a little less accurate. ``"hh"``: full 8-path two-pass (Hirschmüller), most
        memory (O(H·W·D)) and slowest. ``"hh4"``: 4 paths, two passes.
    block_size : int
        Odd matching block size (1–11 typical; 5 for event images).
    P1, P2 : int, optional
        Smoothness penalties; default ``8·block_size²`` and ``32·block_size²``
        (OpenCV's sample values for one channel). P2 > P1.
    uniqueness : int
        OpenCV ``uniquenessRatio`` in percent (0 disables).
    disp12_max_diff : int
        Largest left-right disparity difference (px) kept; -1 disables the LR check.
    speckle_window : int
        Largest speckle region (pixels) removed; 0 disables the filter.
    speckle_range : int
        Largest disparity step (px) inside one region.
    pre_filter_cap : int
        Clip of OpenCV's x-derivative prefilter (1–63).
    """

    max_disp: int = 64
    mode: str = "sgbm"
    block_size: int = 5
    P1: int | None = None
    P2: int | None = None
    uniqueness: int = 10
    disp12_max_diff: int = 1
    speckle_window: int = 100
    speckle_range: int = 2
    pre_filter_cap: int = 63

    def __post_init__(self):
        check_int("max_disp", self.max_disp, minimum=1, maximum=4096)
        check_choice("mode", self.mode, MODES)
        bs = check_int("block_size", self.block_size, minimum=1, maximum=51)
        if bs % 2 == 0:
            raise ClassicalError(f"block_size: expected an odd number, found {bs}")
        p1, p2 = self.penalties
        check_int("P1", p1, minimum=0)
        check_int("P2", p2, minimum=0)
        if p2 <= p1:
            raise ClassicalError(f"P2: must be greater than P1 ({p1}), found {p2}")
        check_int("uniqueness", self.uniqueness, minimum=0, maximum=100)
        check_int("disp12_max_diff", self.disp12_max_diff, minimum=-1)
        check_int("speckle_window", self.speckle_window, minimum=0)
        check_int("speckle_range", self.speckle_range, minimum=0)
        check_int("pre_filter_cap", self.pre_filter_cap, minimum=1, maximum=63)

    @property
    def penalties(self) -> tuple[int, int]:
        """(P1, P2) with the defaults resolved."""
        area = self.block_size * self.block_size
        p1 = 8 * area if self.P1 is None else self.P1
        p2 = 32 * area if self.P2 is None else self.P2
        return p1, p2

    @property
    def num_disparities(self) -> int:
        """OpenCV's numDisparities: max_disp rounded up to a multiple of 16."""
        return -(-self.max_disp // 16) * 16

    def create(self):
        """A configured ``cv2.StereoSGBM`` object."""
        p1, p2 = self.penalties
        return _cv2().StereoSGBM.create(
            minDisparity=0, numDisparities=self.num_disparities, blockSize=self.block_size, P1=p1, P2=p2,
            disp12MaxDiff=self.disp12_max_diff, preFilterCap=self.pre_filter_cap, uniquenessRatio=self.uniqueness,
            speckleWindowSize=self.speckle_window, speckleRange=self.speckle_range, mode=_mode_flag(self.mode))


def from_opencv_disparity(raw: np.ndarray, max_disp: int) -> np.ndarray:
    """OpenCV's int16 fixed-point disparity (×16, invalid < 0) → float32 px, NaN invalid.

    Parameters
    ----------
    raw : ndarray, shape (H, W), int16
    max_disp : int
        Values ≥ max_disp (possible when numDisparities was rounded up) become NaN.

    Returns
    -------
    disparity : ndarray, shape (H, W), float32
    """
    d = raw.astype(np.float32) / 16.0
    d[(raw < 0) | (d >= max_disp)] = np.nan
    return d


def textured(image: np.ndarray, block_size: int) -> np.ndarray:
    """Pixels whose ``block_size`` × ``block_size`` window holds some horizontal intensity change.

    Only a change along the row can tell one disparity from another; where the window is flat
    along x, every disparity costs the same and OpenCV's answer is its tie-break (often 0).

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8
    block_size : int
        Odd window size in pixels.

    Returns
    -------
    mask : ndarray, shape (H, W), bool
    """
    step = np.zeros(image.shape, np.uint8)
    step[:, 1:] = image[:, 1:] != image[:, :-1]
    step[:, :-1] |= step[:, 1:]
    kernel = np.ones((block_size, block_size), np.uint8)
    return _cv2().dilate(step, kernel, borderType=_cv2().BORDER_CONSTANT, borderValue=0).astype(bool)


def _confidence(disp: np.ndarray, disp_right: np.ndarray) -> np.ndarray:
    """Left-right agreement × neighbourhood support, in [0, 1], 0 where NaN.

    ``lr = exp(-Δ²/2)`` with Δ the difference between the left disparity and the right
    view's disparity at ``x - d``; ``support`` = fraction of the 8 neighbours with an
    answer within 1 px.
    """
    h, w = disp.shape
    valid = np.isfinite(disp)
    conf = np.zeros((h, w), np.float32)
    if not valid.any():
        return conf
    ys, xs = np.nonzero(valid)
    xr = np.rint(xs - disp[ys, xs]).astype(np.int64)
    lr = np.zeros(ys.size, np.float32)
    inside = np.flatnonzero((xr >= 0) & (xr < w))
    delta = np.abs(disp[ys[inside], xs[inside]] - disp_right[ys[inside], xr[inside]])
    matched = np.isfinite(delta)
    lr[inside[matched]] = np.exp(-0.5 * delta[matched] ** 2)
    padded = np.pad(disp, 1, constant_values=np.nan)
    support = np.zeros((h, w), np.float32)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                nb = padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
                with np.errstate(invalid="ignore"):
                    support += (np.abs(nb - disp) <= 1.0)
    conf[ys, xs] = (lr * support[ys, xs] / 8.0).astype(np.float32)
    return conf


def sgm(left_bins, right_bins, *, max_disp: int = 64, mode: str = "sgbm", block_size: int = 5, P1: int | None = None,
        P2: int | None = None, uniqueness: int = 10, lr_check: bool = True, disp12_max_diff: int = 1,
        speckle_window: int = 100, speckle_range: int = 2, pre_filter_cap: int = 63,
        return_confidence: bool = False, times_us=None, window_us=None, representation: str = "count"):
    """Semi-global matching with OpenCV's StereoSGBM on single-channel bins or event streams.

    Parameters
    ----------
    left_bins, right_bins : ndarray, shape (H, W), (1, H, W) or (N, 1, H, W), or EventStream
        Rectified single-channel bins (the axis before H, W is channels; anything else,
        e.g. a 2-channel count image or an [H, W, 3] picture, raises ShapeError): uint8
        used as is, other numeric dtypes mapped per frame by
        :func:`hybridstereo.representations.normalize_to_uint8`. Multi-channel
        representations are reduced first with
        :func:`hybridstereo.representations.to_single_channel`. Event streams are
        binned at ``times_us`` (bin end times, µs) over ``window_us``.
    max_disp, mode, block_size, P1, P2, uniqueness, speckle_window, speckle_range, pre_filter_cap
        See :class:`SGBMSettings`.
    lr_check : bool
        Left-right consistency check (OpenCV ``disp12MaxDiff = disp12_max_diff``);
        False disables it.
    disp12_max_diff : int
        Largest left-right difference kept (px) when ``lr_check``.
    return_confidence : bool
        Also return a confidence map: left-right agreement ``exp(-Δ²/2)`` (Δ against a
        right-view match computed on the mirrored pair) times the fraction of the 8
        neighbours that agree within 1 px; 0 where the disparity is NaN. Costs one
        more SGBM run.
    times_us : int or array_like of int, optional
        Bin end times in µs (streams only).
    window_us : int, optional
        Bin length in µs (streams only).
    representation : {"count", "binary", "time_surface"}
        Single-channel image made from streams (see
        :func:`hybridstereo.classical.bins_as_uint8`).

    Returns
    -------
    disparity : ndarray, shape (H, W) or (N, H, W), float32
        ``(N, H, W)`` for ``[N, 1, H, W]`` inputs or a 1-D ``times_us``.
        Left-view disparity in px (right pixel ``x - d`` sees left pixel ``x``), NaN
        where OpenCV gives no answer and where the left block has no horizontal texture
        (see :func:`textured`).
    confidence : ndarray, same shape, float32
        Only with ``return_confidence``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> left = (rng.random((60, 120)) * 255).astype(np.uint8)
    >>> d = sgm(left, np.roll(left, -9, axis=1), max_disp=32)
    >>> float(np.nanmedian(d[:, 40:110]))
    9.0
    """
    if not isinstance(lr_check, (bool, np.bool_)):
        raise ClassicalError(f"lr_check: expected a bool, found {lr_check!r}")
    settings = SGBMSettings(max_disp=max_disp, mode=mode, block_size=block_size, P1=P1, P2=P2,
                            uniqueness=uniqueness, disp12_max_diff=disp12_max_diff if lr_check else -1,
                            speckle_window=speckle_window, speckle_range=speckle_range,
                            pre_filter_cap=pre_filter_cap)
    left8, right8, batched = bins_as_uint8(left_bins, right_bins, times_us=times_us, window_us=window_us,
                                           representation=representation)
    matcher = SGBMMatcher(settings)
    pairs = [matcher._compute(a, b, return_confidence) for a, b in zip(left8, right8)]
    disp = np.stack([d for d, _ in pairs])
    conf = np.stack([c for _, c in pairs]) if return_confidence else None
    if not batched:
        disp = disp[0]
        conf = conf[0] if return_confidence else None
    return (disp, conf) if return_confidence else disp


class SGBMMatcher(StereoMatcher):
    """OpenCV StereoSGBM as a matcher object: ``SGBMMatcher.create(max_disp=64).compute(left, right)``.

    The same answers as :func:`sgm` (float32 px, NaN where OpenCV gives no answer or the left block
    has no horizontal texture); ``compute(..., return_confidence=True)`` adds :func:`sgm`'s
    confidence. The configured ``cv2.StereoSGBM`` is built once and reused.

    Parameters
    ----------
    settings : SGBMSettings, optional
    """

    settings_type = SGBMSettings

    def __init__(self, settings: SGBMSettings | None = None):
        super().__init__(settings)
        self._cv = self.settings.create()

    def _compute(self, left8, right8, with_confidence):
        s = self.settings
        width = left8.shape[1]
        if s.num_disparities + s.block_size // 2 >= width:
            raise ClassicalError(
                f"max_disp: OpenCV searches {s.num_disparities} disparities (max_disp={s.max_disp} rounded up "
                f"to a multiple of 16) and needs images wider than that + block_size // 2; found width {width}: lower "
                "max_disp or use census_sgm"
            )
        d = from_opencv_disparity(self._cv.compute(left8, right8), s.max_disp)
        d[~textured(left8, s.block_size)] = np.nan
        if not with_confidence:
            return d, None
        raw_right = self._cv.compute(np.ascontiguousarray(right8[:, ::-1]), np.ascontiguousarray(left8[:, ::-1]))
        return d, _confidence(d, from_opencv_disparity(raw_right, s.max_disp)[:, ::-1])
