"""The DSEC-like sequence folder of DESIGN §3: writer (used by the simulator) and reader.

::

    <sequence>/
      events/left/events.h5, events/right/events.h5   # DSEC layout, one time base
      disparity/timestamps.txt                        # absolute µs, one label a line
      disparity/event/000000.png ...                  # uint16 round(d·256), 0 = invalid
      images/<camera>/000000.png, images/<camera>/timestamps.txt   # optional APS frames
      calibration/cam_to_cam.yaml                     # optional
      meta.json                                       # width, height, t_offset_us + user keys

Times in ``timestamps.txt`` are absolute (stream t + t_offset_us) as in DSEC; the
reader returns them on the recording's base.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from .._atomic import PendingOutput, check_target, storage_error
from ..events import EventStream
from ._errors import RecordingError, StorageError, where
from ._h5 import DsecH5Source, H5EventWriter
from ._recording import Recording, check_sensor_size

CAMERAS = ("left", "right")
#: Largest disparity a uint16 PNG stores (65535 / 256 px).
MAX_PNG_DISPARITY = 65535 / 256.0
_RESERVED_META = ("width", "height", "t_offset_us")


def _cv2():
    import cv2

    return cv2


def disparity_to_png_array(disparity) -> np.ndarray:
    """float32 disparity [H, W] (NaN invalid) -> uint16 round(d·256), 0 = invalid.

    Raises :class:`RecordingError` for negative or too large (> 255.99 px) finite values.
    A valid disparity below 1/512 px rounds to 0 and so reads back as invalid (KITTI rule).
    """
    d = np.asarray(disparity)
    if d.ndim != 2 or d.dtype.kind != "f":
        raise RecordingError(f"disparity must be a float [H, W] array, found {d.dtype} {d.shape}")
    finite = np.isfinite(d)
    if (np.isinf(d)).any():
        raise RecordingError("disparity has ±inf; use NaN for invalid pixels")
    bad = finite & ((d < 0) | (d > MAX_PNG_DISPARITY))
    if bad.any():
        i = np.argwhere(bad)[0]
        raise RecordingError(
            f"disparity {d[tuple(i)]} at (y={i[0]}, x={i[1]}) outside [0, {MAX_PNG_DISPARITY:.3f}] px "
            "storable in a uint16 PNG"
        )
    out = np.zeros(d.shape, dtype=np.uint16)
    out[finite] = np.round(d[finite].astype(np.float64) * 256.0).astype(np.uint16)
    return out


def png_array_to_disparity(values: np.ndarray) -> np.ndarray:
    """uint16 PNG values -> float32 disparity in px, NaN where 0."""
    d = values.astype(np.float32) / np.float32(256.0)
    d[values == 0] = np.nan
    return d


def write_disparity_png(path, disparity) -> None:
    """Write a KITTI/DSEC disparity PNG (uint16, d·256, 0 invalid)."""
    arr = disparity_to_png_array(disparity)
    if not _cv2().imwrite(str(path), arr):
        raise RecordingError(f"{where(path)}OpenCV could not write the PNG")


def read_disparity_png(path) -> np.ndarray:
    """Read a KITTI/DSEC disparity PNG as float32 px, NaN invalid, shape (H, W)."""
    if not Path(path).is_file():
        raise RecordingError(f"{where(path)}no such file")
    arr = _cv2().imread(str(path), _cv2().IMREAD_UNCHANGED)
    if arr is None:
        raise RecordingError(f"{where(path)}not a readable PNG")
    if arr.dtype != np.uint16 or arr.ndim != 2:
        raise RecordingError(f"{where(path)}disparity PNG must be single-channel uint16, found {arr.dtype} {arr.shape}")
    return png_array_to_disparity(arr)


def present(path) -> bool:
    """True for a regular file (or a link to one), False when nothing is there.

    Anything else at ``path`` (a folder, a dangling link, a link loop) raises
    :class:`RecordingError`: it would otherwise read as "no labels" or "no camera".
    """
    p = Path(path)
    if p.is_file():
        return True
    if not os.path.lexists(p):
        return False
    kind = "a folder" if p.is_dir() else "a dangling or looping symbolic link" if p.is_symlink() else "not a regular file"
    raise RecordingError(f"{where(path)}expected a file, found {kind}")


def _read_timestamps(path) -> np.ndarray:
    """Integer µs timestamps, one a line (``#`` comments and blank lines skipped), non-decreasing."""
    if not present(path):
        raise RecordingError(f"{where(path)}missing timestamps file")
    try:
        text = Path(path).read_bytes().decode("ascii")
    except UnicodeDecodeError as exc:
        line = Path(path).read_bytes()[:exc.start].count(b"\n") + 1
        raise RecordingError(f"{where(path)}line {line} has a non-ASCII byte (0x{exc.object[exc.start]:02x}); "
                             "expected integer µs timestamps") from None
    except OSError as exc:
        raise RecordingError(f"{where(path)}cannot read: {exc}") from None
    values = []
    for k, line in enumerate(text.splitlines()):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            values.append(int(line))
        except ValueError:
            raise RecordingError(f"{where(path)}line {k + 1} is not an integer µs timestamp: {line[:40]!r}") from None
    t = np.asarray(values, dtype=np.int64)
    if t.size > 1 and (np.diff(t) < 0).any():
        i = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
        raise RecordingError(f"{where(path)}timestamps decrease at entry {i}")
    return t


def _write_timestamps(path, t_abs) -> None:
    Path(path).write_text("".join(f"{int(t)}\n" for t in t_abs))


class SequenceWriter:
    """Write one sequence folder (DESIGN §3) atomically.

    Everything goes to a hidden sibling folder that is renamed onto ``seq_dir``
    when the ``with`` block (or :meth:`close`) succeeds; an exception (a full disk
    included: :class:`RecordingError`) removes it, so no half-written sequence is ever
    left, and the folders of killed writers are removed by the next writer of ``seq_dir``.

    Parameters
    ----------
    seq_dir : path-like
        Sequence folder to create. It must not exist unless ``overwrite=True``.
    width, height : int
        Sensor size in pixels (stored in meta.json and the h5 attributes).
    t_offset_us : int, optional
        ``/t_offset`` of both event files: they store t − t_offset_us as uint32. The
        appended streams, labels and frames all use one time axis (absolute time);
        the reader returns them relative to ``t_offset_us``. Default: 0 when the first
        chunk's times fit uint32, else that chunk's first t.
    compression : {"blosc", "zstd", "gzip", "lzf", None}
        Filter of the event files.

    Examples
    --------
    >>> with SequenceWriter(tmp / "seq", width=346, height=260) as w:   # doctest: +SKIP
    ...     w.append_events("left", left_chunk)
    ...     w.add_disparity(50_000, disparity)
    """

    def __init__(self, seq_dir, *, width: int, height: int, t_offset_us: int | None = None,
                 compression: str | None = "blosc", overwrite: bool = False):
        self.width, self.height = check_sensor_size((width, height), seq_dir)
        self.seq_dir = check_target(seq_dir, overwrite, RecordingError)
        self._compression = compression
        self._t_offset = None if t_offset_us is None else int(t_offset_us)
        try:
            self.seq_dir.parent.mkdir(parents=True, exist_ok=True)
            self._out = PendingOutput(self.seq_dir, overwrite=overwrite, error=RecordingError, storage=StorageError)
            self._tmp = self._out.tmp
            self._tmp.mkdir()
        except OSError as exc:
            raise storage_error(self.seq_dir, exc, StorageError) from exc
        self._writers: dict[str, H5EventWriter] = {}
        self._labels: list[int] = []
        self._frames: dict[str, list[int]] = {}
        self._meta: dict = {}
        self._has_calibration = False
        self._done = False

    @property
    def t_offset_us(self) -> int | None:
        return self._t_offset

    def _check_camera(self, camera) -> str:
        if camera not in CAMERAS:
            raise RecordingError(f"camera must be one of {CAMERAS}, got {camera!r}")
        return camera

    def _check_open(self) -> None:
        if self._done:
            raise RecordingError(f"{where(self.seq_dir)}writer is closed")

    def _check_time(self, t_us, what: str) -> int:
        if not isinstance(t_us, (int, np.integer)) or isinstance(t_us, bool):
            raise RecordingError(f"{what}: t_us must be an integer (µs), got {t_us!r}")
        return int(t_us)

    def append_events(self, camera: str, events: EventStream) -> None:
        """Append a time-ordered chunk of ``camera``'s events (chunks may be of any size)."""
        self._check_open()
        camera = self._check_camera(camera)
        if not isinstance(events, EventStream):
            raise RecordingError(f"append_events: events must be an EventStream, got {type(events).__name__}")
        if (events.width, events.height) != (self.width, self.height):
            raise RecordingError(
                f"append_events({camera!r}): stream sensor {events.width}x{events.height} differs from the "
                f"sequence's {self.width}x{self.height}"
            )
        if len(events) == 0:
            return
        if self._t_offset is None:
            t = events.t
            self._t_offset = 0 if 0 <= t[0] and t[-1] < 2**32 else int(t[0])
        w = self._writers.get(camera)
        if w is None:
            d = self._tmp / "events" / camera
            d.mkdir(parents=True)
            w = H5EventWriter(d / "events.h5", width=self.width, height=self.height,
                              t_offset_us=self._t_offset, compression=self._compression)
            self._writers[camera] = w
        w.append(events)

    def add_disparity(self, t_us: int, disparity) -> None:
        """Add the left-view disparity label at ``t_us`` (µs, the appended streams' time axis), in time order.

        ``disparity`` is float [H, W] in px with NaN invalid; it is stored as uint16
        round(d·256) so values read back to the nearest 1/256 px.
        """
        self._check_open()
        t_us = self._check_time(t_us, "add_disparity")
        d = np.asarray(disparity)
        if d.shape != (self.height, self.width):
            raise RecordingError(f"add_disparity: expected shape ({self.height}, {self.width}), found {d.shape}")
        if self._labels and t_us < self._labels[-1]:
            raise RecordingError(f"add_disparity: t_us={t_us} is before the previous label ({self._labels[-1]})")
        folder = self._tmp / "disparity" / "event"
        folder.mkdir(parents=True, exist_ok=True)
        write_disparity_png(folder / f"{len(self._labels):06d}.png", d)
        self._labels.append(t_us)

    def add_frame(self, camera: str, t_us: int, image) -> None:
        """Add an APS frame (uint8 [H, W]) of ``camera`` at ``t_us`` (µs, the streams' time axis), in time order."""
        self._check_open()
        camera = self._check_camera(camera)
        t_us = self._check_time(t_us, "add_frame")
        img = np.asarray(image)
        if img.dtype != np.uint8 or img.shape != (self.height, self.width):
            raise RecordingError(
                f"add_frame: expected uint8 ({self.height}, {self.width}), found {img.dtype} {img.shape}"
            )
        times = self._frames.setdefault(camera, [])
        if times and t_us < times[-1]:
            raise RecordingError(f"add_frame({camera!r}): t_us={t_us} is before the previous frame ({times[-1]})")
        folder = self._tmp / "images" / camera
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{len(times):06d}.png"
        if not _cv2().imwrite(str(path), img):
            raise RecordingError(f"{where(path)}OpenCV could not write the PNG")
        times.append(t_us)

    def set_calibration(self, calibration) -> None:
        """Store the rig calibration as ``calibration/cam_to_cam.yaml`` (an object with ``to_yaml(path)``)."""
        self._check_open()
        if not callable(getattr(calibration, "to_yaml", None)):
            raise RecordingError(
                f"set_calibration: expected an object with to_yaml(path) (StereoCalibration), got "
                f"{type(calibration).__name__}"
            )
        folder = self._tmp / "calibration"
        folder.mkdir(exist_ok=True)
        calibration.to_yaml(folder / "cam_to_cam.yaml")
        self._has_calibration = True

    def set_meta(self, meta: dict) -> None:
        """Store JSON-serialisable metadata in ``meta.json`` (width/height/t_offset_us are added)."""
        self._check_open()
        if not isinstance(meta, dict):
            raise RecordingError(f"set_meta: expected a dict, got {type(meta).__name__}")
        for k in _RESERVED_META:
            if k in meta:
                raise RecordingError(f"set_meta: key {k!r} is written by the writer itself; rename it")
        try:
            json.dumps(meta)
        except (TypeError, ValueError) as exc:
            raise RecordingError(f"set_meta: meta is not JSON-serialisable: {exc}") from None
        self._meta = dict(meta)

    def close(self) -> None:
        """Finish all files and move the folder into place."""
        if self._done:
            return
        try:
            for camera in CAMERAS:
                if camera not in self._writers:
                    d = self._tmp / "events" / camera
                    d.mkdir(parents=True)
                    self._writers[camera] = H5EventWriter(d / "events.h5", width=self.width, height=self.height,
                                                          t_offset_us=self._t_offset or 0,
                                                          compression=self._compression)
            for w in self._writers.values():
                w.close()
            offset = self._t_offset or 0
            if self._labels:  # the events' own time axis = absolute (file t + t_offset), as in DSEC
                _write_timestamps(self._tmp / "disparity" / "timestamps.txt", self._labels)
            for camera, times in self._frames.items():
                _write_timestamps(self._tmp / "images" / camera / "timestamps.txt", times)
            meta = {"width": self.width, "height": self.height, "t_offset_us": offset, **self._meta}
            (self._tmp / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        except BaseException as exc:
            self.abort()
            failure = self._out.failed(exc)
            if failure is exc:
                raise
            raise failure from exc
        self._done = True
        self._out.commit()

    def abort(self) -> None:
        """Discard everything written so far."""
        for w in self._writers.values():
            w.abort()
        self._done = True
        self._out.discard()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


def _load_calibration(path: Path):
    """The sequence's ``cam_to_cam.yaml`` as a :class:`~hybridstereo.geometry.StereoCalibration`."""
    import yaml

    from ..geometry import StereoCalibration

    try:
        intrinsics = (yaml.safe_load(path.read_text()) or {}).get("intrinsics", {})
        # DSEC's own file holds four cameras: the event pair is cam0 (left) and cam3 (right)
        pair = {"left": "cam0", "right": "cam3"} if isinstance(intrinsics, dict) and "cam3" in intrinsics else {}
        return StereoCalibration.from_yaml(path, **pair)
    except (ValueError, OSError, KeyError, TypeError, AttributeError, yaml.YAMLError) as exc:  # CalibrationError: ValueError
        raise RecordingError(f"{where(path)}cannot read the calibration: {exc}") from exc


def _calibration_size(calibration) -> tuple[int, int] | None:
    for attr in ("size", "resolution", "image_size"):
        v = getattr(calibration, attr, None)
        if v is not None:
            try:
                return check_sensor_size(tuple(int(a) for a in v))
            except (TypeError, ValueError):
                return None
    return None


class Sequence(Recording):
    """A sequence folder (DESIGN §3) opened for reading: cameras ``left``/``right`` plus labels.

    Use :func:`open_sequence`. Label times, frame times and events share the base
    :attr:`t_offset_us`.
    """

    def __init__(self, seq_dir, *, sensor_size=None):
        root = Path(seq_dir)
        if not root.is_dir():
            raise RecordingError(f"{where(root)}not a sequence folder (no such directory)")
        self._root = root
        meta_path = root / "meta.json"
        self._meta = {}
        if present(meta_path):
            try:
                self._meta = json.loads(meta_path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise RecordingError(f"{where(meta_path)}invalid JSON: {exc}") from None
            if not isinstance(self._meta, dict):
                raise RecordingError(f"{where(meta_path)}must hold a JSON object")
        calib_path = root / "calibration" / "cam_to_cam.yaml"
        self._calibration = _load_calibration(calib_path) if present(calib_path) else None
        stored, stored_from = None, "the file"
        if "width" in self._meta and "height" in self._meta:
            stored = (self._meta["width"], self._meta["height"])
            stored_from = str(meta_path)
        elif _calibration_size(self._calibration) is not None:
            stored, stored_from = _calibration_size(self._calibration), str(calib_path)
        cams = [c for c in CAMERAS if present(root / "events" / c / "events.h5")]
        if not cams:
            raise RecordingError(f"{where(root)}no events/left/events.h5 or events/right/events.h5")
        sources = []
        try:
            for c in cams:
                sources.append(DsecH5Source(root / "events" / c / "events.h5", c, sensor_size=sensor_size,
                                            stored_size=stored, stored_from=stored_from))
        except BaseException:
            for s in sources:
                s.close()
            raise
        super().__init__(root, sources, format="sequence")
        disp_ts = root / "disparity" / "timestamps.txt"
        self._label_abs = _read_timestamps(disp_ts) if present(disp_ts) else np.empty(0, dtype=np.int64)
        for i in range(self._label_abs.size):
            p = self._disparity_path(i)
            if not p.is_file():
                raise RecordingError(f"{where(p)}missing: timestamps.txt lists {self._label_abs.size} labels")

    def _disparity_path(self, i: int) -> Path:
        return self._root / "disparity" / "event" / f"{i:06d}.png"

    @property
    def meta(self) -> dict:
        """Contents of ``meta.json`` (a copy)."""
        return dict(self._meta)

    @property
    def calibration(self):
        """The rig calibration (StereoCalibration when available), or ``None``."""
        return self._calibration

    @property
    def label_times_us(self) -> np.ndarray:
        """Label times in µs on the recording's base, int64 [N]."""
        return self._label_abs - np.int64(self.t_offset_us)

    def __len__(self) -> int:
        return int(self._label_abs.size)

    def disparity(self, i: int) -> np.ndarray:
        """Disparity label ``i``: float32 [H, W] in px, NaN invalid."""
        n = len(self)
        if not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise RecordingError(f"{where(self._root)}label index {i!r} out of range for {n} labels")
        d = read_disparity_png(self._disparity_path(int(i) % n))
        if d.shape != (self.sensor_size[1], self.sensor_size[0]):
            raise RecordingError(
                f"{where(self._disparity_path(int(i) % n))}shape {d.shape} differs from the sensor "
                f"({self.sensor_size[1]}, {self.sensor_size[0]})"
            )
        return d

    def frames(self, camera: str) -> list[tuple[int, np.ndarray]]:
        """APS frames ``(t_us, uint8 [H, W])`` of ``camera``; empty when none were recorded."""
        camera = self.resolve_camera(camera)
        folder = self._root / "images" / camera
        ts = folder / "timestamps.txt"
        if not present(ts):
            ts = self._root / "images" / "timestamps.txt"  # DSEC keeps one file for both cameras
        if not folder.is_dir() or not present(ts):
            return []
        times = _read_timestamps(ts) - np.int64(self.t_offset_us)
        cv2 = _cv2()
        out = []
        for k, t in enumerate(times):
            p = folder / f"{k:06d}.png"
            img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED) if p.is_file() else None
            if img is None:
                raise RecordingError(f"{where(p)}missing or unreadable frame ({ts} lists {times.size})")
            out.append((int(t), img))
        return out

    def samples(self, window_us: int, num_bins: int = 1) -> Iterator[dict]:
        """One dict per label: events before it, the disparity and the label time.

        Each dict has ``left``/``right`` (the :class:`EventStream` of ``[t - window_us, t)``,
        or, with ``num_bins > 1``, a list of the ``num_bins`` consecutive windows ending at
        t, oldest first), ``disparity`` (float32 [H, W], NaN invalid), ``t_us`` and ``index``.
        """
        if not isinstance(window_us, (int, np.integer)) or window_us <= 0:
            raise RecordingError(f"window_us must be a positive integer, got {window_us!r}")
        if not isinstance(num_bins, (int, np.integer)) or num_bins < 1:
            raise RecordingError(f"num_bins must be a positive integer, got {num_bins!r}")
        for i, t in enumerate(self.label_times_us):
            t = int(t)
            sample = {"index": i, "t_us": t, "disparity": self.disparity(i)}
            for c in self.cameras:
                if num_bins == 1:
                    sample[c] = self.events(c, t - window_us, t)
                else:
                    full = self.events(c, t - num_bins * window_us, t)
                    ends = t - window_us * np.arange(num_bins - 1, -1, -1, dtype=np.int64)
                    sample[c] = full.bins(ends, window_us)
            yield sample


def open_sequence(seq_dir, *, sensor_size=None) -> Sequence:
    """Open a sequence folder written by :class:`SequenceWriter` or laid out like DSEC."""
    return Sequence(seq_dir, sensor_size=sensor_size)
