"""The methods ``hybridstereo eval`` compares, each adapted to one interface.

Every method reads, causally, the events it needs before the label time from the
recording (the bin itself, plus history for the projector phase, the
reconstruction or the temporal network) and returns float32 ``[H, W]`` disparity
with NaN where it gives no answer. The events + frames network also reads the newest APS
frame pair at or before the label time (``recording.frames(camera)``, at a chosen frame rate).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from .._errors import ShapeError

#: Default disparity range of the classical matchers (px): f·B ≈ 20 px·m on the DAVIS346 rig,
#: so 96 px covers every depth beyond 0.21 m; OpenCV needs a multiple of 16.
CLASSICAL_MAX_DISP = 96


@dataclasses.dataclass
class StreamMethod:
    """A method that maps the left/right events of ``[t − history, t)`` to a disparity map.

    Attributes
    ----------
    name : str
    run : callable
        ``run(left, right, t_us, window_us, meta) -> float32 [H, W]``; ``meta`` is the
        recording's ``meta.json`` (e.g. the projector frequency), ``{}`` when it has none.
    history_us : int
        Events read before the bin's start (0: the bin only).
    num_bins : int
        Bins of ``window_us`` the method needs before ``t`` (labels without them are skipped).
    parameters : int or None
        Learned parameters (None for classical methods).
    device : str
    precision : str or None
        ``"fp32"`` / ``"bf16"`` as resolved for a learned method (None for classical methods).
    key : dict
        JSON-able settings that change the method's answers (search range, weights SHA-256,
        precision, modality, ...): part of the key under which ``eval`` keeps finished results.
    """

    name: str
    run: Callable
    history_us: int = 0
    num_bins: int = 1
    parameters: int | None = None
    device: str = "cpu"
    precision: str | None = None
    key: dict = dataclasses.field(default_factory=dict)

    def predict(self, recording, t_us: int, window_us: int) -> np.ndarray:
        start = max(0, t_us - max(self.num_bins * window_us, window_us + self.history_us))
        left = recording.events("left", start, t_us)
        right = recording.events("right", start, t_us)
        meta = getattr(recording, "meta", {}) or {}
        return np.asarray(self.run(left, right, t_us, window_us, meta), dtype=np.float32)


def _sgbm(max_disp: int) -> StreamMethod:
    from ..classical import sgm

    return StreamMethod("sgbm", lambda l, r, t, w, meta: sgm(l, r, times_us=t, window_us=w, max_disp=max_disp))


def _sgm_reconstruction(max_disp: int) -> StreamMethod:
    from ..classical import ReconstructionSettings, sgm_on_reconstruction

    settings = ReconstructionSettings()
    # the high-pass forgets events older than a few 1/α: read 5 time constants of history
    history_us = int(5.0 / settings.alpha_per_us)
    return StreamMethod("sgm_recon",
                        lambda l, r, t, w, meta: sgm_on_reconstruction(l, r, t, settings=settings, max_disp=max_disp),
                        history_us=history_us)


def _census(max_disp: int) -> StreamMethod:
    from ..classical import census_sgm

    return StreamMethod("census", lambda l, r, t, w, meta: census_sgm(l, r, times_us=t, window_us=w, max_disp=max_disp))


def _census_pattern(max_disp: int) -> StreamMethod:
    from ..classical import pattern_sgm

    def run(left, right, t_us, window_us, meta):
        # a known projector frequency is used as is; otherwise it is estimated from the events
        return pattern_sgm(left, right, t_us, window_us, f_mod=meta.get("projector_frequency_hz"),
                           max_disp=max_disp)

    # pattern_sgm estimates each bin's projector phase from the 0.5 s before its end
    return StreamMethod("census_pattern", run, history_us=500_000)


def _learned(model: str, *, weights=None, precision: str = "auto", device: str = "cpu", guided: bool = False,
             max_disp: int = CLASSICAL_MAX_DISP, guidance=None) -> StreamMethod:
    from .. import resolve_precision
    from ..learned import check_device, classical_hints, load_network, predict, prepare_for_inference

    check_device(device)
    precision = resolve_precision(precision, device)  # before loading: an unsupported precision fails fast
    # as predict(model=...) resolves it: missing shipped weights raise MissingWeightsError saying how to
    # train them; a file holding the other network raises WeightsError
    network = load_network(model, weights).eval()
    num_bins = int(getattr(network.settings, "num_bins", 1))
    n_params = sum(p.numel() for p in network.parameters())
    network = prepare_for_inference(network, precision).to(device)

    seeded = model == "activeeventnet_plus_seeded"

    def run(left, right, t_us, window_us, meta):
        hints = confidence = None
        if guided or seeded:  # census_pattern first: its answers guide the network, or seed the seeded one
            hints, confidence = classical_hints(left, right, t_us, window_us, method="census_pattern",
                                                f_mod=meta.get("projector_frequency_hz"), max_disp=max_disp)
        return predict(left, right, model=network, times_us=t_us, window_us=window_us, precision=precision,
                       device=device, hints=hints, hint_confidence=confidence,
                       guidance=guidance if guided else None)

    # census_pattern estimates each bin's projector phase from the 0.5 s before its end
    return StreamMethod(f"{model}_guided" if guided else model, run,
                        history_us=500_000 if guided or seeded else 0, num_bins=num_bins, parameters=n_params,
                        device=str(device), precision=precision)


@dataclasses.dataclass
class FramedStreamMethod(StreamMethod):
    """A :class:`StreamMethod` that also sees APS frames: ``run(left, right, t_us, window_us, meta, frames)``.

    ``frames`` is ``(left uint8 [H, W], right uint8 [H, W], age_us)`` — the newest pair at or before
    ``t_us`` among the frames kept at ``frame_rate_hz`` (:func:`hybridstereo.learned.subsample_frames`)
    — or None when the recording has no frame that old yet. A recording's frames are read once (on
    its first label, i.e. in the runner's warm-up) and kept while it is the current one.
    """

    frame_rate_hz: float = 15.0
    _frames: tuple | None = dataclasses.field(default=None, repr=False)

    def _recording_frames(self, recording):
        from ..learned import MissingFramesError, recorded_rate_hz, subsample_frames

        if self._frames is not None and self._frames[0] is recording:
            return self._frames[1:]
        per_camera = []
        for camera in ("left", "right"):
            frames = recording.frames(camera)
            if not frames:
                raise MissingFramesError(
                    f"{getattr(recording, 'root', 'recording')}: method {self.name} needs APS frames but the "
                    f"{camera} camera has none; simulate with `hybridstereo simulate-dataset --aps-rate 30` or "
                    "evaluate with --modality events")
            per_camera.append(frames)
        times = np.array([t for t, _ in per_camera[0]], dtype=np.int64)
        if [t for t, _ in per_camera[1]] != times.tolist():
            raise ShapeError(f"{self.name}: left and right APS frames have different time stamps")
        recorded = recorded_rate_hz(times)
        if recorded and self.frame_rate_hz > 1.01 * recorded:
            raise ShapeError(f"{self.name}: frame_rate_hz={self.frame_rate_hz} is above the recording's APS rate "
                             f"({recorded:.3g} Hz)")
        keep = subsample_frames(times, self.frame_rate_hz)
        images = [np.stack([frames[k][1] for k in keep]) if keep.size else None for frames in per_camera]
        self._frames = (recording, times[keep], *images)
        return self._frames[1:]

    def predict(self, recording, t_us: int, window_us: int) -> np.ndarray:
        from ..learned import newest_frames

        times, left_frames, right_frames = self._recording_frames(recording)
        (index,), (age,) = newest_frames(times, [t_us])
        frames = None if index < 0 else (left_frames[index], right_frames[index], float(age))
        start = max(0, t_us - max(self.num_bins * window_us, window_us + self.history_us))
        left = recording.events("left", start, t_us)
        right = recording.events("right", start, t_us)
        meta = getattr(recording, "meta", {}) or {}
        return np.asarray(self.run(left, right, t_us, window_us, meta, frames), dtype=np.float32)


def _weights_frame_rate(weights) -> float | None:
    """The ``frame_rate_hz`` a training run recorded in its weights file (None when it did not)."""
    import json

    from ..learned import read_weights, shipped_weights_path

    path = shipped_weights_path("activeeventnet_plus_fusion") if weights is None else weights
    try:
        _, meta = read_weights(path)
        rate = float(json.loads(meta["train_settings"])["frame_rate_hz"])
    except (KeyError, ValueError, TypeError):
        return None
    return rate if rate > 0 else None


def _fusion(*, weights=None, precision: str = "auto", device: str = "cpu", modality: str | None = None,
            frame_rate_hz: float | None = None) -> StreamMethod:
    from .. import resolve_precision
    from ..learned import ModelSettingsError, check_device, load_network, predict, prepare_for_inference
    from ..learned import MODALITIES

    check_device(device)
    precision = resolve_precision(precision, device)

    network = load_network("activeeventnet_plus_fusion", weights).eval()
    trained = network.settings.modality
    modality = trained if modality is None else modality
    if modality not in MODALITIES:
        raise ModelSettingsError(f"modality must be one of {', '.join(MODALITIES)}, got {modality!r}")
    if modality != trained and not (modality == "events" and trained == "events+frames"):
        raise ModelSettingsError(f"modality {modality!r}: the weights were trained for {trained!r} (an "
                                 "'events+frames' network also runs as 'events'; otherwise train for the modality)")
    n_params = sum(p.numel() for p in network.parameters())
    network = prepare_for_inference(network, precision).to(device)

    def run(left, right, t_us, window_us, meta, frames):
        if frames is None and modality == "frames":  # no frame yet: no answer
            return np.full((left.height, left.width), np.nan, dtype=np.float32)
        extra = {}
        if frames is not None:
            extra = dict(frames_left=frames[0], frames_right=frames[1], frame_times_us=[t_us - int(frames[2])])
        return predict(left, right, model=network, times_us=t_us, window_us=window_us, precision=precision,
                       device=device, **extra)

    num_bins = int(network.settings.num_bins)
    if modality == "events":
        return StreamMethod("activeeventnet_plus_fusion",
                            lambda l, r, t, w, meta: run(l, r, t, w, meta, None), num_bins=num_bins,
                            parameters=n_params, device=str(device), precision=precision)
    rate = frame_rate_hz if frame_rate_hz is not None else (_weights_frame_rate(weights) or 15.0)
    if not rate > 0:
        raise ModelSettingsError(f"frame_rate_hz must be positive for modality {modality!r}, got {rate!r}")
    return FramedStreamMethod("activeeventnet_plus_fusion", run, num_bins=num_bins, parameters=n_params,
                              device=str(device), precision=precision, frame_rate_hz=float(rate))


#: Method name → factory; factories take the options of :func:`make_method`.
METHOD_NAMES = ("sgbm", "sgm_recon", "census", "census_pattern", "activeeventnet", "activeeventnet_plus",
                "activeeventnet_guided", "activeeventnet_plus_guided", "activeeventnet_plus_fusion",
                "activeeventnet_plus_seeded")


def make_method(name: str, *, max_disp: int = CLASSICAL_MAX_DISP, weights=None, precision: str = "auto",
                device: str = "cpu", modality: str | None = None, frame_rate_hz: float | None = None,
                guidance=None) -> StreamMethod:
    """Build one of :data:`METHOD_NAMES`.

    ``max_disp`` is the classical matchers' search range (the networks keep their own);
    ``weights``/``precision``/``device`` apply to the learned methods (``precision="auto"``: bf16
    only on a CPU with AMX-BF16, see :func:`hybridstereo.resolve_precision`; ``weights=None``:
    the shipped weights of the network, e.g. ``activeeventnet.safetensors`` for
    ``activeeventnet_guided``; missing shipped weights raise
    :class:`~hybridstereo.learned.MissingWeightsError` saying how to train them).
    ``activeeventnet_plus_seeded`` runs ``census_pattern`` first and refines its answers (the seed).
    ``*_guided`` runs ``census_pattern`` first and passes its answers and confidence to the
    network as hints (Gaussian modulation, ``guidance``: a :class:`~hybridstereo.learned.GuidanceSettings`,
    None: its defaults); ``max_disp`` is then the hint matcher's range.
    ``activeeventnet_plus_fusion`` (events + frames) also reads the recording's APS frames:
    ``modality`` (None: the one the weights were trained for; an ``"events+frames"`` network also
    runs as ``"events"``, exactly its events-only path) and ``frame_rate_hz`` (None: the rate the
    training run recorded in the weights file, else 15 Hz) — the newest frame pair at or before each
    label among those kept at that rate; with ``"frames"`` a label with no frame yet gets no answer.
    """
    if name in ("sgbm", "sgm_recon", "census", "census_pattern"):
        factory = {"sgbm": _sgbm, "sgm_recon": _sgm_reconstruction, "census": _census,
                   "census_pattern": _census_pattern}[name]
        method = factory(max_disp)
        method.key = {"max_disp": max_disp}
        return method
    if name not in METHOD_NAMES:
        raise ShapeError(f"unknown method {name!r}; choose from {', '.join(METHOD_NAMES)}")
    if name in ("activeeventnet", "activeeventnet_plus"):
        method = _learned(name, weights=weights, precision=precision, device=device)
    elif name == "activeeventnet_plus_seeded":
        method = _learned(name, weights=weights, precision=precision, device=device, max_disp=max_disp)
        method.key = {"max_disp": max_disp, "seed": "census_pattern"}
    elif name in ("activeeventnet_guided", "activeeventnet_plus_guided"):
        method = _learned(name.removesuffix("_guided"), weights=weights, precision=precision, device=device,
                          guided=True, max_disp=max_disp, guidance=guidance)
        method.key = {"max_disp": max_disp, "guidance": repr(guidance)}
    else:
        method = _fusion(weights=weights, precision=precision, device=device, modality=modality,
                         frame_rate_hz=frame_rate_hz)
        method.key = {"modality": modality, "frame_rate_hz": getattr(method, "frame_rate_hz", None)}
    from ..learned import shipped_weights_path

    path = shipped_weights_path(name.removesuffix("_guided")) if weights is None else weights
    method.key.update(weights_sha256=file_sha256(path), precision=method.precision)
    return method


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
