"""``convert``: any readable recording to a DSEC h5, sequence folder, AEDAT4, bag, npz or text file."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from .._atomic import check_target
from ..events import EventStream
from ._errors import RecordingError, where
from ._open import open as open_recording

OUTPUT_FORMATS = ("h5", "sequence", "aedat4", "ros1", "ros2", "npz", "text")
_BY_SUFFIX = {".h5": "h5", ".hdf5": "h5", ".aedat4": "aedat4", ".bag": "ros1", ".npz": "npz", ".txt": "text",
              ".csv": "text"}


def output_format(path, format: str | None = None) -> str:
    """The output format named by ``format`` or by the extension of ``path`` (a folder means ``sequence``)."""
    if format is not None:
        if format not in OUTPUT_FORMATS:
            raise RecordingError(f"output format must be one of {OUTPUT_FORMATS}, got {format!r}")
        return format
    suffix = Path(path).suffix.lower()
    if suffix in _BY_SUFFIX:
        return _BY_SUFFIX[suffix]
    if suffix == "":
        return "sequence"
    raise RecordingError(f"{where(path)}cannot tell the output format from {suffix!r}; pass format= one of "
                         f"{OUTPUT_FORMATS}")


def _windows(rec, camera, window_us):
    """``(window starts, end)`` covering the camera's events, or ``None`` without events."""
    rng = rec.time_range_us(camera)
    if rng is None:
        return None
    return list(range(rng[0], rng[1], window_us)), rng[1]


def convert(src, dst, *, format: str | None = None, sensor_size=None, window_us: int = 1_000_000,
            cameras=None, compression: str | None = "blosc", progress: Callable | None = None,
            overwrite: bool = False, **open_options) -> dict:
    """Convert a recording, window by window where the output allows (bounded memory).

    Parameters
    ----------
    src : path-like
        Anything :func:`hybridstereo.io.open` reads.
    dst : path-like
        Output; its extension picks the format (``.h5``, ``.aedat4``, ``.bag``, ``.npz``, ``.txt``/``.csv``,
        or a folder name without extension for a sequence folder), or pass ``format``.
        ``ros2`` writes a ROS2 bag folder.
    cameras : sequence of str, optional
        Cameras to convert (default all; ``h5`` and ``text`` take exactly one, ``sequence``
        needs cameras that resolve to ``left``/``right``).
    progress : callable, optional
        ``progress(n_done_windows, n_total_windows)`` after each window (the CLI passes tqdm).
    window_us : int
        Window length used to stream h5/sequence/AEDAT4 outputs.
    overwrite : bool
        Replace an existing ``dst`` (else :class:`RecordingError`). Every output is written under a
        temporary name beside ``dst`` and renamed into place when complete, so an interrupted or
        failed conversion leaves the previous ``dst`` (or none) and of two conversions racing for one
        new ``dst`` exactly one succeeds.

    Returns
    -------
    info : dict
        ``format``, ``cameras``, ``events`` (per camera), ``t_offset_us``, ``t_unit`` (when the input reports one).

    Notes
    -----
    Absolute times are kept: output t + its offset = input t + ``Recording.t_offset_us``
    (text output stores the offset as a ``# t_offset_us N`` line).
    """
    fmt = output_format(dst, format)
    dst = check_target(dst, overwrite, RecordingError)
    if not isinstance(window_us, (int, np.integer)) or window_us <= 0:
        raise RecordingError(f"window_us must be a positive integer, got {window_us!r}")
    with open_recording(src, sensor_size=sensor_size, **open_options) as rec:
        cams = list(rec.cameras) if cameras is None else [rec.resolve_camera(c) for c in cameras]
        if fmt in ("h5", "text") and len(cams) != 1:
            raise RecordingError(f"{where(src)}{fmt} output holds one camera; the input has {cams} "
                                 "(choose one with cameras=[...])")
        offset = rec.t_offset_us
        plans = {c: _windows(rec, c, int(window_us)) for c in cams}
        total = sum(len(p[0]) for p in plans.values() if p is not None)
        done = [0]

        def windows(camera):
            plan = plans[camera]
            if plan is None:
                return
            starts, end = plan
            for a in starts:
                yield rec.events(camera, a, min(a + int(window_us), end))
                done[0] += 1
                if progress is not None:
                    progress(done[0], total)

        counts = {c: 0 for c in cams}
        if fmt == "h5":
            from ._h5 import H5EventWriter

            (c,) = cams
            w_, h_ = rec.camera_sensor_size(c)
            with H5EventWriter(dst, width=w_, height=h_, t_offset_us=offset, compression=compression,
                               overwrite=overwrite) as w:
                for s in windows(c):
                    w.append(s.shift_time(offset))
                    counts[c] += len(s)
        elif fmt == "sequence":
            from ._dataset import SequenceWriter

            sides = {}
            for c in cams:
                side = c if c in ("left", "right") else next((a for a in ("left", "right")
                                                              if _alias(rec, a) == c), None)
                if side is None:
                    raise RecordingError(f"{where(src)}camera {c!r} is neither left nor right; a sequence folder "
                                         "holds cameras left/right")
                sides[c] = side
            w_, h_ = rec.sensor_size
            with SequenceWriter(dst, width=w_, height=h_, t_offset_us=offset, compression=compression,
                                overwrite=overwrite) as w:
                for c in cams:
                    for s in windows(c):
                        w.append_events(sides[c], s.shift_time(offset))
                        counts[c] += len(s)
                    for t, img in rec.frames(c):
                        if img.ndim == 2 and img.dtype == np.uint8 and img.shape == (h_, w_):
                            w.add_frame(sides[c], t + offset, img)
                w.set_meta({"converted_from": str(src), "source_format": rec.format})
        elif fmt == "aedat4":
            from ._aedat4 import Aedat4Writer

            frames = {c: rec.frames(c) for c in cams}
            triggers = {c: rec.triggers(c) for c in cams}
            has_frames, has_triggers = any(frames.values()), any(len(t) for t in triggers.values())
            with Aedat4Writer(dst, {c: rec.camera_sensor_size(c) for c in cams}, frames=has_frames,
                              triggers=has_triggers, t_offset_us=offset,
                              compression="lz4" if compression else None, overwrite=overwrite) as w:
                for c in cams:
                    for s in windows(c):
                        w.append_events(c, s)
                        counts[c] += len(s)
                    for t, img in frames[c]:
                        w.add_frame(c, t, img)
                    if has_triggers and len(triggers[c]):
                        w.add_triggers(c, triggers[c]["t"], triggers[c]["type"])
        elif fmt in ("ros1", "ros2"):
            from ._rosbag import BagWriter

            topics = {c: (c if c.startswith("/") else f"/{c}/events") for c in cams}
            with BagWriter(dst, {topics[c]: rec.camera_sensor_size(c) for c in cams}, t_offset_us=offset,
                           ros=fmt, overwrite=overwrite) as w:
                for c in cams:
                    for s in windows(c):
                        w.append_events(topics[c], s)
                        counts[c] += len(s)
        else:
            streams = {}
            for c in cams:
                parts = list(windows(c))
                streams[c] = EventStream.concatenate(parts) if parts else EventStream.empty(*rec.camera_sensor_size(c))
                counts[c] = len(streams[c])
            if fmt == "npz":
                from ._text import write_npz

                write_npz(dst, {c.strip("/").replace("/", "_"): s for c, s in streams.items()}, t_offset_us=offset,
                          overwrite=overwrite)
            else:
                from ._text import write_text

                write_text(dst, next(iter(streams.values())), t_unit="us", t_offset_us=offset, overwrite=overwrite)
        info = {"format": fmt, "cameras": cams, "events": counts, "t_offset_us": offset}
        if hasattr(rec, "t_unit"):
            info["t_unit"] = rec.t_unit
        return info


def _alias(rec, side):
    try:
        return rec.resolve_camera(side)
    except RecordingError:
        return None
