"""Rectification of events with a precomputed forward table (DESIGN §2).

A forward table maps each raw (distorted) pixel to rectified coordinates: it is
``cv2.undistortPoints`` with the rectifying rotation R and projection P, evaluated
once at every raw pixel centre. (``cv2.initUndistortRectifyMap`` is the inverse
map, rectified → raw, used to resample *images*; events need the forward one.)
This is the layout of DSEC's ``rectify_map.h5``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._atomic import GuardedFile, atomic_output
from .._errors import ShapeError
from ..events import EVENT_DTYPE, EventStream
from ._calibration import StereoCalibration
from ._errors import CalibrationError
from ._kernels import remap_events_kernel

#: undistortPoints stops after 5 iterations by default; iterate to convergence instead.
_UNDISTORT_CRITERIA = (3, 100, 1e-10)  # cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS


def forward_rectify_map(calibration: StereoCalibration, camera: str = "left") -> np.ndarray:
    """Rectified coordinates of every raw pixel of one camera.

    Returns
    -------
    rectify_map : ndarray, shape (H, W, 2), float32
        ``rectify_map[y, x] = (x_rect, y_rect)`` for the raw pixel centre (x, y).
    """
    import cv2

    if not isinstance(calibration, StereoCalibration):
        raise CalibrationError(f"calibration must be a StereoCalibration, got {type(calibration).__name__}")
    cam = calibration.camera(camera)
    h, w = calibration.shape
    if calibration.is_rectified:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        return np.stack([xx, yy], axis=-1)
    yy, xx = np.mgrid[0:h, 0:w]
    pts = np.stack([xx.ravel(), yy.ravel()], axis=-1).astype(np.float64).reshape(-1, 1, 2)
    if cam["model"] == "equidistant":
        out = cv2.fisheye.undistortPoints(pts, cam["K"], cam["dist"].reshape(4, 1), R=cam["R_rect"],
                                          P=cam["P_rect"], criteria=_UNDISTORT_CRITERIA)
    else:
        out = cv2.undistortPoints(pts, cam["K"], cam["dist"], R=cam["R_rect"], P=cam["P_rect"],
                                  criteria=_UNDISTORT_CRITERIA)
    return out.reshape(h, w, 2).astype(np.float32)


def _check_map(rectify_map, name: str = "rectify_map") -> np.ndarray:
    m = np.asarray(rectify_map)
    if m.ndim != 3 or m.shape[2] != 2 or m.dtype.kind != "f":
        raise ShapeError(f"{name}: expected a float array of shape (H, W, 2), found {m.dtype} {m.shape}")
    return m


def pack_table(rectify_map: np.ndarray, width: int, height: int) -> np.ndarray:
    """Round a forward map to the nearest rectified pixel and pack it for the kernel.

    Coordinates are rounded half up (``floor(v + 0.5)``); a raw pixel whose rounded
    target is outside ``[0, width) × [0, height)`` or not finite maps to -1.

    Returns
    -------
    table : ndarray, shape (H·W,), int32
        ``(ry << 16) | rx``, or -1.
    """
    m = _check_map(rectify_map).astype(np.float64)
    rx = np.floor(m[..., 0] + 0.5)
    ry = np.floor(m[..., 1] + 0.5)
    with np.errstate(invalid="ignore"):
        inside = np.isfinite(rx) & np.isfinite(ry) & (rx >= 0) & (rx < width) & (ry >= 0) & (ry < height)
    table = np.full(m.shape[:2], -1, dtype=np.int32)
    table[inside] = (ry[inside].astype(np.int32) << 16) | rx[inside].astype(np.int32)
    return table.ravel()


class EventRectifier:
    """Rectify the events of one camera through a precomputed forward table.

    Parameters
    ----------
    calibration : StereoCalibration
        The pair's calibration; the rectified image has the raw image's size.
    camera : {"left", "right"}

    Examples
    --------
    >>> from hybridstereo.geometry import StereoCalibration, EventRectifier
    >>> rect = EventRectifier(StereoCalibration.ideal(), camera="left")
    >>> rect.rectify_map.shape
    (260, 346, 2)
    """

    def __init__(self, calibration: StereoCalibration, camera: str = "left"):
        m = forward_rectify_map(calibration, camera)
        self._init(m, calibration.width, calibration.height, camera)

    def _init(self, rectify_map: np.ndarray, width: int, height: int, camera: str | None) -> None:
        m = np.array(rectify_map, dtype=np.float32)
        m.flags.writeable = False
        self._map = m
        self._raw_shape = m.shape[:2]
        self._width, self._height = int(width), int(height)
        self._table = pack_table(m, self._width, self._height)
        self._table.flags.writeable = False
        h, w = self._raw_shape
        yy, xx = np.mgrid[0:h, 0:w].astype(np.int32)
        # an ideal rig's table maps every pixel onto itself: rectify() then returns its input
        self._identity = (w, h) == (self._width, self._height) and np.array_equal(
            self._table, ((yy << 16) | xx).ravel()
        )
        self.camera = camera

    @classmethod
    def from_map(cls, rectify_map, *, width: int | None = None, height: int | None = None) -> "EventRectifier":
        """Build from a forward map (e.g. DSEC's ``rectify_map.h5``).

        Parameters
        ----------
        rectify_map : ndarray, shape (H, W, 2)
            ``(x_rect, y_rect)`` per raw pixel.
        width, height : int, optional
            Size of the rectified image; defaults to the raw size (W, H).
        """
        m = _check_map(rectify_map)
        obj = cls.__new__(cls)
        obj._init(m, m.shape[1] if width is None else width, m.shape[0] if height is None else height, None)
        return obj

    @property
    def rectify_map(self) -> np.ndarray:
        """Forward map, shape (H, W, 2), float32, read-only."""
        return self._map

    @property
    def table(self) -> np.ndarray:
        """Packed rounded table (see :func:`pack_table`), read-only."""
        return self._table

    @property
    def output_size(self) -> tuple[int, int]:
        """``(width, height)`` of the rectified image."""
        return (self._width, self._height)

    def rectify(self, stream: EventStream) -> tuple[EventStream, int]:
        """Rectified events (rounded to the nearest pixel) and how many were dropped.

        Events whose rectified position leaves the image are dropped; the order
        (and so time sorting) of the others is kept. The input is not modified; when
        the table is the identity (an ideal rig) the input stream itself is returned.

        Returns
        -------
        rectified : EventStream
            On the rectified sensor (:attr:`output_size`).
        n_dropped : int
        """
        if not isinstance(stream, EventStream):
            raise CalibrationError(f"stream must be an EventStream, got {type(stream).__name__}")
        h, w = self._raw_shape
        if stream.shape != (h, w):
            raise CalibrationError(
                f"stream sensor {stream.width}x{stream.height} does not match the calibration's raw image {w}x{h}"
            )
        if self._identity:
            return stream, 0
        ev = stream.events
        out = np.empty(len(ev), dtype=EVENT_DTYPE)
        n = remap_events_kernel(ev, self._table, np.int64(w), out) if len(ev) else 0
        # keep the buffer when most events survive; copy small survivors so the big buffer is freed
        kept = out[:n] if n > len(ev) // 2 else out[:n].copy()
        return EventStream._wrap(kept, self._width, self._height), int(len(ev) - n)


class StereoRectifier:
    """Rectify a left/right pair of event streams with one calibration (two forward tables).

    Building the tables costs one ``undistortPoints`` over every pixel per camera
    (~0.1 s at 346×260); build once and reuse for every window of a recording.

    Parameters
    ----------
    calibration : StereoCalibration

    Attributes
    ----------
    left, right : EventRectifier
    calibration : StereoCalibration
        The ideal calibration of the rectified views (``calibration.rectified()``).
    """

    def __init__(self, calibration: StereoCalibration):
        self.left = EventRectifier(calibration, "left")
        self.right = EventRectifier(calibration, "right")
        self.calibration = calibration.rectified()

    def rectify(self, left: EventStream, right: EventStream) -> tuple[EventStream, EventStream, dict]:
        """Rectified left and right streams and ``{"left": n_dropped, "right": n_dropped}``."""
        lr, nl = self.left.rectify(left)
        rr, nr = self.right.rectify(right)
        return lr, rr, {"left": nl, "right": nr}


def write_rectify_map_h5(path, rectify_map) -> None:
    """Write a forward map in DSEC's ``rectify_map.h5`` layout (dataset ``rectify_map``, (H, W, 2) float32)."""
    import h5py

    m = _check_map(rectify_map)
    with atomic_output(path, overwrite=True) as tmp:  # replaced whole; a full disk is an OSError, not a crash
        raw = GuardedFile(tmp)
        with h5py.File(raw, "w") as f:
            f.create_dataset("rectify_map", data=m.astype(np.float32))
        raw.close()
        if raw.failure is not None:
            raise raw.failure


def read_rectify_map_h5(path) -> np.ndarray:
    """Read DSEC's ``rectify_map.h5``: the forward map, shape (H, W, 2), float32."""
    import h5py
    import hdf5plugin  # noqa: F401 - registers the compression filters DSEC files use

    p = Path(path)
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise CalibrationError(f"{p}: cannot open as HDF5 ({exc})") from exc
    with f:
        if "rectify_map" not in f:
            raise CalibrationError(f"{p}: missing dataset 'rectify_map' (found {sorted(f.keys())})")
        m = f["rectify_map"][()]
    return _check_map(m, f"{p}: rectify_map").astype(np.float32)
