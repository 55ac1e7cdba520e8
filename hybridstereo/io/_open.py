"""``hybridstereo.io.open``: choose the reader from the file's content and check its extension."""

from __future__ import annotations

import builtins
import os
from pathlib import Path

from ._errors import RecordingError, where
from ._recording import Recording

_MAGIC = (
    (b"\x89HDF\r\n\x1a\n", "h5"),
    (b"#!AER-DAT4.0", "aedat4"),
    (b"#ROSBAG V2.0", "ros1"),
    (b"\x89MCAP0\r\n", "ros2"),
    (b"SQLite format 3\x00", "ros2"),
    (b"\x93NUMPY", "npy"),
    (b"PK\x03\x04", "npz"),
    (b"PK\x05\x06", "npz"),
)
_EXTENSIONS = {
    ".h5": "h5", ".hdf5": "h5", ".hdf": "h5",
    ".aedat4": "aedat4",
    ".bag": "ros1",
    ".mcap": "ros2", ".db3": "ros2",
    ".npy": "npy", ".npz": "npz",
    ".txt": "text", ".csv": "text",
}
FORMATS = ("sequence", "h5", "aedat4", "ros1", "ros2", "npy", "npz", "text")


def _sniff_file(path: Path) -> str | None:
    with builtins.open(path, "rb") as fh:
        head = fh.read(4096)
    for magic, fmt in _MAGIC:
        if head.startswith(magic):
            return fmt
    if path.stat().st_size > 512:
        from ._h5 import check_hdf5_header

        try:
            check_hdf5_header(path)  # HDF5 with a user block
            return "h5"
        except RecordingError:
            pass
    if head:
        try:
            text = head.decode("ascii")
        except UnicodeDecodeError:
            return None
        if any(ch.isdigit() for ch in text):
            return "text"
    return None


def detect_format(path) -> str:
    """Name of the reader :func:`open` would use for ``path`` (one of ``FORMATS``).

    Raises :class:`RecordingError` when the content is not recognised or the
    extension names another format than the content.
    """
    p = Path(path)
    if p.is_dir():
        if any(os.path.lexists(p / "events" / c / "events.h5") for c in ("left", "right")):
            return "sequence"
        if (p / "metadata.yaml").is_file():
            return "ros2"
        if any(p.glob("*_event_npys_corrected")):
            raise RecordingError(
                f"{where(p)}this is a sample folder of the paper's dataset (per-sample .npy, not a recording); "
                "use hybridstereo.io.paper.PaperDataset"
            )
        raise RecordingError(
            f"{where(p)}folder is neither a sequence (events/left/events.h5, events/right/events.h5) "
            "nor a ROS2 bag (metadata.yaml)"
        )
    if not p.exists():
        raise RecordingError(f"{where(p)}no such file or directory")
    if not p.is_file():
        raise RecordingError(f"{where(p)}not a regular file")
    content = _sniff_file(p)
    ext = _EXTENSIONS.get(p.suffix.lower())
    if content is None:
        hint = f" (extension {p.suffix!r} suggests {ext}, but the content does not match)" if ext else ""
        raise RecordingError(
            f"{where(p)}unrecognised recording format{hint}; known: HDF5 (DSEC/MVSEC), AEDAT4, ROS1 bag, "
            "ROS2 bag (folder/.db3/.mcap), .npy, .npz, 't x y p' text"
        )
    if ext is not None and ext != content:
        raise RecordingError(
            f"{where(p)}extension {p.suffix!r} says {ext} but the content is {content}; the file is mislabelled "
            "(rename it or convert it)"
        )
    return content


def open(path, *, sensor_size=None, left: str | None = None, right: str | None = None, **options) -> Recording:
    """Open any supported recording as a :class:`Recording`.

    Parameters
    ----------
    path : path-like
        A file (DSEC/MVSEC HDF5, AEDAT4, ROS1 ``.bag``, ROS2 ``.db3``/``.mcap``, ``.npy``,
        ``.npz``, ``t x y p`` text) or folder (DSEC-like sequence, ROS2 bag).
    sensor_size : (width, height), optional
        Used when the file stores no resolution (else the file's own wins and a
        disagreeing argument is an error); without either, max coordinate + 1 with a
        :class:`SensorSizeWarning`.
    left, right : str, optional
        Camera names that ``"left"``/``"right"`` should resolve to, for files whose names
        do not say it (e.g. AEDAT4 cameras named by serial number).
    **options
        Passed to the format's reader (e.g. ``t_unit="s"`` for text, ``topics=`` for bags).

    Raises
    ------
    RecordingError
        Unknown, mislabelled, truncated or corrupted files, events outside the
        sensor or out of time order; the message names the file and the problem.
    """
    rec = _open(path, sensor_size, options)
    try:
        for alias, camera in (("left", left), ("right", right)):
            if camera is not None:
                rec.set_alias(alias, camera)
    except BaseException:
        rec.close()
        raise
    return rec


def _open(path, sensor_size, options) -> Recording:
    fmt = detect_format(path)
    p = Path(path)
    if fmt == "sequence":
        from ._dataset import open_sequence

        return open_sequence(p, sensor_size=sensor_size, **options)
    if fmt == "h5":
        from ._h5 import read_h5_recording

        return read_h5_recording(p, sensor_size=sensor_size, **options)
    if fmt == "aedat4":
        from ._aedat4 import read_aedat4

        return read_aedat4(p, sensor_size=sensor_size, **options)
    if fmt in ("ros1", "ros2"):
        from ._rosbag import read_bag

        return read_bag(p, sensor_size=sensor_size, **options)
    from ._text import read_npy_recording, read_text_recording

    if fmt in ("npy", "npz"):
        return read_npy_recording(p, sensor_size=sensor_size, **options)
    return read_text_recording(p, sensor_size=sensor_size, **options)
