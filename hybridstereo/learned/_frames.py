"""APS frames for the events + frames model: which frames a given frame rate keeps, and which one each label sees.

Recordings store frames at one rate (e.g. the simulator's ``aps_rate_hz``); lower rates are
subsampled from them deterministically by :func:`subsample_frames`, and every label takes the
newest kept frame at or before its time (:func:`newest_frames`), however old — the network gets
the age and ignores frames older than its ``max_frame_age_us``.
"""

from __future__ import annotations

import numpy as np

from ._errors import ModelSettingsError

# frame times are whole µs: a frame meant for a period's end may be rounded up to 0.5 µs past it
_ROUNDING = 1e-3


class MissingFramesError(FileNotFoundError):
    """APS frames were asked for (a frame rate > 0) but a recording has none (the message says how to add them)."""


def subsample_frames(frame_times_us, rate_hz: float) -> np.ndarray:
    """Indices of the frames kept at ``rate_hz``: the last frame of each period ``((j − 1)/rate, j/rate]``.

    A camera at ``rate_hz`` delivers its frame at the end of each period (the simulator's frame k
    ends at ``(k + 1)/rate``), so subsampling a recording at a multiple of ``rate_hz`` keeps exactly
    the frames that camera would have taken (15 Hz from 30 Hz: every second frame, 5 Hz: every
    sixth); at a rate that does not divide the recorded one the kept frames are as evenly spaced
    as the recording allows (their mean rate is ``rate_hz``). A rate at or above the recorded one
    keeps every frame.

    Parameters
    ----------
    frame_times_us : array of int, shape (F,)
        Frame times (µs), sorted.
    rate_hz : float
        Frame rate to keep, > 0.

    Returns
    -------
    keep : ndarray, shape (K,), int64
        Increasing indices into ``frame_times_us``.
    """
    times = np.asarray(frame_times_us, dtype=np.int64).reshape(-1)
    if not (isinstance(rate_hz, (int, float, np.integer, np.floating)) and rate_hz > 0):
        raise ModelSettingsError(f"frame_rate_hz must be a positive number, got {rate_hz!r}")
    if np.any(np.diff(times) < 0):
        raise ModelSettingsError("frame_times_us: must be sorted (oldest frame first)")
    if times.size == 0:
        return np.empty(0, dtype=np.int64)
    period = np.ceil(times * (float(rate_hz) / 1e6) - _ROUNDING).astype(np.int64)
    last_of_period = np.append(period[1:] != period[:-1], True)
    return np.flatnonzero(last_of_period).astype(np.int64)


def recorded_rate_hz(frame_times_us) -> float:
    """Frame rate of a recording, from its median frame spacing (0 with fewer than two frames)."""
    times = np.asarray(frame_times_us, dtype=np.int64).reshape(-1)
    if times.size < 2:
        return 0.0
    return 1e6 / float(np.median(np.diff(times)))


def newest_frames(frame_times_us, label_times_us) -> tuple[np.ndarray, np.ndarray]:
    """For each label, the index of the newest frame at or before it and its age.

    Returns
    -------
    index : ndarray, shape (N,), int64
        Into ``frame_times_us``; −1 where no frame is that old.
    age_us : ndarray, shape (N,), float32
        Label time minus frame time (µs); +inf where there is no frame.
    """
    frames = np.asarray(frame_times_us, dtype=np.int64).reshape(-1)
    labels = np.asarray(label_times_us, dtype=np.int64).reshape(-1)
    index = np.searchsorted(frames, labels, side="right") - 1
    age = np.where(index >= 0, labels - frames[np.clip(index, 0, None)] if frames.size else 0, np.inf)
    return index.astype(np.int64), age.astype(np.float32)


def select_frames(recording, camera: str, label_times_us, rate_hz: float, *, where: str = "recording"):
    """The frame of ``camera`` each label sees at ``rate_hz``: ``(frames uint8 [N, H, W], age_us float32 [N])``.

    Labels with no frame yet get a zero image and age +inf (the network then uses events only).

    Raises
    ------
    MissingFramesError
        The recording holds no frames of ``camera``.
    ModelSettingsError
        ``rate_hz`` is above the recorded frame rate.
    """
    frames = recording.frames(camera)
    if not frames:
        raise MissingFramesError(
            f"{where}: frame_rate_hz={rate_hz} asks for APS frames but the {camera} camera has none "
            f"(no images/{camera}/); simulate the dataset with frames (`hybridstereo simulate-dataset "
            f"--aps-rate 30` or DatasetPlan(aps_rate_hz=30)) or use frame_rate_hz=0 / modality 'events'")
    times = np.array([t for t, _ in frames], dtype=np.int64)
    recorded = recorded_rate_hz(times)
    if recorded and rate_hz > 1.01 * recorded:
        raise ModelSettingsError(f"{where}: frame_rate_hz={rate_hz} is above the recorded APS rate "
                                 f"({recorded:.3g} Hz); record frames at the highest rate needed")
    keep = subsample_frames(times, rate_hz)
    index, age = newest_frames(times[keep], label_times_us)
    shape = frames[0][1].shape
    images = np.stack([frames[keep[i]][1] if i >= 0 else np.zeros(shape, np.uint8) for i in index]) \
        if index.size else np.empty((0, *shape), np.uint8)
    return images.astype(np.uint8, copy=False), age
