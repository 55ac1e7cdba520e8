"""Training data: representations precomputed once per split into memory-mapped ``.npy`` files.

``precompute_split(dataset_root, split, cache_dir, ...)`` reads every sequence of
``dataset_root/<split>/`` (the layout of ``hybridstereo simulate-dataset``, DESIGN §3) through
:func:`hybridstereo.io.dataset.open_sequence` and writes ``cache_dir/<split>/``:

``left.npy``, ``right.npy``
    ``[N, T, H, W]`` uint8 class codes for the paper image (0 white, 1 ON red, 2 OFF blue) — 12× smaller
    than the float image and expanded on load — or ``[N, T, C, H, W]`` float16 for any other
    representation of :mod:`hybridstereo.representations` with its defaults (a time surface decays
    with ``tau_us = window_us / 3``).
``disparity.npy``
    ``[N, H, W]`` float32, NaN invalid.
``frames_left.npy``, ``frames_right.npy``, ``frame_age_us.npy``
    Only with ``frame_rate_hz`` > 0 (events + frames training): per sample the newest APS frame
    pair at or before the label time among the frames kept at that rate
    (:func:`~hybridstereo.learned._frames.subsample_frames`), uint8 ``[N, H, W]`` (zeros where
    none exists yet), and its age, float32 ``[N]`` µs (+inf where none exists yet).
``index.json``
    The settings, and per sample its sequence and label time.

Each sample's T bins end at ``t, t − window_us, …`` and come from its own sequence; labels whose
first bin would start before the window of the sequence's first label are skipped (with T = 1 every
label is kept), so no temporal window ever crosses a sequence boundary. Loading is a memory-map slice: it never stalls a training step.
"""

from __future__ import annotations

import contextlib
import json
import logging
from pathlib import Path

import numpy as np
import torch

from ._errors import ModelSettingsError
from ._frames import select_frames

log = logging.getLogger("hybridstereo.train")


@contextlib.contextmanager
def keep_torch_threads():
    """Restore torch's intra-op thread count on exit: the first Numba call of the representations
    (its threading layer) was seen to raise it, which on a loaded CPU made training ~20× slower."""
    threads = torch.get_num_threads()
    try:
        yield
    finally:
        torch.set_num_threads(threads)


_PAPER_PALETTE_RGB = np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=np.float32)


def paper_palette() -> torch.Tensor:
    """``[3 codes, 3 channels]`` float32: the normalised colours of the paper image's codes 0 white, 1 ON, 2 OFF."""
    from ..representations import IMAGENET_MEAN, IMAGENET_STD

    mean, std = np.asarray(IMAGENET_MEAN, np.float32), np.asarray(IMAGENET_STD, np.float32)
    return torch.from_numpy((_PAPER_PALETTE_RGB - mean) / std)  # [3 codes, 3 channels]


def decode_paper_codes(codes, palette: torch.Tensor | None = None) -> torch.Tensor:
    """``[T, H, W]`` paper-image codes (0 white, 1 ON, 2 OFF) -> ``[T, 3, H, W]`` float32 network input.

    ``palette``: :func:`paper_palette` computed once by a caller that decodes many samples.
    """
    palette = paper_palette() if palette is None else palette
    t = torch.from_numpy(np.ascontiguousarray(codes)).long()
    return palette[t].permute(0, 3, 1, 2).contiguous()


def _paper_codes(stream, ends, window_us):
    from ..representations import paper_image

    img = paper_image(stream, times_us=ends, window_us=window_us, normalize=False)  # [N, 3, H, W] in {0, 1}
    return np.where(img[:, 1] > 0.5, 0, np.where(img[:, 2] > 0.5, 2, 1)).astype(np.uint8)


def _representation(name, stream, ends, window_us):
    from .. import representations

    fn = getattr(representations, name, None)
    if fn is None or name.startswith("_") or not callable(fn):
        raise ModelSettingsError(f"representation {name!r} is not a function of hybridstereo.representations")
    extra = {"tau_us": window_us / 3.0} if name == "time_surface" else {}  # decays to e^-3 over one bin
    out = np.asarray(fn(stream, times_us=ends, window_us=window_us, **extra), dtype=np.float32)
    return (out[:, None] if out.ndim == 3 else out).astype(np.float16)


def precompute_split(dataset_root, split: str, cache_dir, *, window_us: int, num_bins: int = 1,
                     representation: str = "paper_image", frame_rate_hz: float = 0.0) -> Path:
    """Precompute ``dataset_root/<split>`` into ``cache_dir/<split>`` (skipped when already complete).

    ``frame_rate_hz`` > 0 also stores each sample's APS frame pair at that rate (see the module
    docstring); every sequence must then hold frames (else
    :class:`~hybridstereo.learned._frames.MissingFramesError`).

    Returns
    -------
    path : Path
        The split's cache folder.
    """
    with keep_torch_threads():
        return _precompute_split(dataset_root, split, cache_dir, window_us=window_us, num_bins=num_bins,
                                 representation=representation, frame_rate_hz=frame_rate_hz)


def _precompute_split(dataset_root, split, cache_dir, *, window_us, num_bins, representation, frame_rate_hz):
    src = Path(dataset_root) / split
    out = Path(cache_dir) / split
    settings = {"window_us": int(window_us), "num_bins": int(num_bins), "representation": representation}
    if not (isinstance(frame_rate_hz, (int, float)) and frame_rate_hz >= 0):
        raise ModelSettingsError(f"frame_rate_hz must be a number ≥ 0 (0 = no frames), got {frame_rate_hz!r}")
    if frame_rate_hz > 0:  # only then: caches written before frames existed keep their key
        settings["frame_rate_hz"] = float(frame_rate_hz)
    index_path = out / "index.json"
    if index_path.is_file() and json.loads(index_path.read_text())["settings"] == settings:
        return out  # a complete cache needs neither the dataset nor its readers (h5py, OpenCV)
    from ..io.dataset import open_sequence

    sequences = sorted(p for p in src.iterdir() if p.is_dir() and not p.name.startswith(".")) if src.is_dir() else []
    if not sequences:
        raise FileNotFoundError(f"{src}: no sequence folders (write a dataset with `hybridstereo simulate-dataset`)")
    lefts, rights, disps, samples = [], [], [], []
    frames = {"frames_left": [], "frames_right": [], "frame_age_us": []}
    log.info("caching %s: %d sequences into %s (window %d µs, %d bins, %s)", src, len(sequences), out, window_us,
             num_bins, representation)
    for k, seq_dir in enumerate(sequences):
        log.info("caching %s (%d/%d)", seq_dir.name, k + 1, len(sequences))
        seq = open_sequence(seq_dir)
        size = tuple(seq.sensor_size)
        if samples and size != first_size:
            raise ModelSettingsError(
                f"{seq_dir}: sensor {size[0]}x{size[1]} differs from {first_size[0]}x{first_size[1]} of "
                f"{first_dir.name}; a precomputed split holds one size (move that sequence to its own split)")
        first_size, first_dir = size, seq_dir
        times = seq.label_times_us
        keep = [i for i, t in enumerate(times) if t - num_bins * window_us >= int(times[0]) - window_us]
        if not keep:
            continue
        ends = (times[keep][:, None] - window_us * np.arange(num_bins - 1, -1, -1)[None, :]).ravel()
        start, stop = int(ends.min()) - window_us, int(ends.max())
        per_camera = []
        for camera in ("left", "right"):
            stream = seq.events(camera, start, stop)
            rep = (_paper_codes(stream, ends, window_us) if representation == "paper_image"
                   else _representation(representation, stream, ends, window_us))
            per_camera.append(rep.reshape(len(keep), num_bins, *rep.shape[1:]))
        lefts.append(per_camera[0])
        rights.append(per_camera[1])
        disps.append(np.stack([seq.disparity(i) for i in keep]).astype(np.float32))
        samples += [{"sequence": seq_dir.name, "t_us": int(times[i])} for i in keep]
        if frame_rate_hz > 0:
            ages = []
            for camera in ("left", "right"):
                images, age = select_frames(seq, camera, times[keep], frame_rate_hz, where=str(seq_dir))
                frames[f"frames_{camera}"].append(images)
                ages.append(age)
            frames["frame_age_us"].append(np.maximum(*ages))  # the older of the two (they are taken together)
    out.mkdir(parents=True, exist_ok=True)
    arrays = [("left", lefts), ("right", rights), ("disparity", disps)]
    if frame_rate_hz > 0:
        arrays += list(frames.items())
    for name, parts in arrays:
        tmp = out / f".{name}.tmp.npy"
        np.save(tmp, np.concatenate(parts))
        tmp.replace(out / f"{name}.npy")
    index_path.write_text(json.dumps({"settings": settings, "samples": samples}))
    return out


class CachedSplit:
    """Memory-mapped samples of one precomputed split.

    ``sample(i, crop=(h, w) or None, offset=(y0, x0))`` returns ``left``, ``right``
    (``[T, C, h, w]`` float32, the network's input) and ``disparity`` (``[h, w]`` float32, NaN invalid);
    a cache with frames (:attr:`has_frames`) adds ``frames_left``, ``frames_right`` (``[1, h, w]``
    float32, normalised by :func:`~hybridstereo.learned.frames_to_tensor`) and ``frame_age_us``
    (0-d float32 tensor, µs; +inf where no frame exists yet).
    """

    def __init__(self, folder):
        folder = Path(folder)
        with keep_torch_threads():
            self._palette = paper_palette()
        index = json.loads((folder / "index.json").read_text())
        self.settings = index["settings"]
        self.samples = index["samples"]
        self.left = np.load(folder / "left.npy", mmap_mode="r")
        self.right = np.load(folder / "right.npy", mmap_mode="r")
        self.disparity = np.load(folder / "disparity.npy", mmap_mode="r")
        self.paper = self.settings["representation"] == "paper_image"
        self.has_frames = float(self.settings.get("frame_rate_hz", 0.0)) > 0
        if self.has_frames:
            self.frames_left = np.load(folder / "frames_left.npy", mmap_mode="r")
            self.frames_right = np.load(folder / "frames_right.npy", mmap_mode="r")
            self.frame_age_us = np.load(folder / "frame_age_us.npy")

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def size(self) -> tuple[int, int]:
        """``(H, W)`` of the stored frames."""
        return tuple(self.disparity.shape[1:])

    @property
    def channels(self) -> int:
        return 3 if self.paper else int(self.left.shape[2])

    def _decode(self, codes):
        codes = np.array(codes)  # a writable copy of the memory-mapped slice
        return decode_paper_codes(codes, self._palette) if self.paper else torch.from_numpy(codes).float()

    def codes(self, i: int, *, crop=None, offset=(0, 0)):
        """Paper-image caches: ``left``, ``right`` codes ``[T, h, w]`` uint8 and ``disparity`` ``[h, w]`` float32."""
        if not self.paper:
            raise ModelSettingsError(f"codes: the cache holds {self.settings['representation']!r}, not paper images")
        y0, x0 = offset
        h, w = crop if crop is not None else self.size
        window = (..., slice(y0, y0 + h), slice(x0, x0 + w))
        return (np.array(self.left[i][window]), np.array(self.right[i][window]),
                np.array(self.disparity[i][window], dtype=np.float32))

    def sample(self, i: int, *, crop=None, offset=(0, 0)):
        y0, x0 = offset
        h, w = crop if crop is not None else self.size
        window = (..., slice(y0, y0 + h), slice(x0, x0 + w))
        out = (self._decode(self.left[i][window]), self._decode(self.right[i][window]),
               torch.from_numpy(np.array(self.disparity[i][window], dtype=np.float32)))
        if not self.has_frames:
            return out
        from ._fusion import frames_to_tensor

        fl, fr = (frames_to_tensor(np.array(f[i][window]))[0] for f in (self.frames_left, self.frames_right))
        return (*out, fl, fr, torch.tensor(float(self.frame_age_us[i]), dtype=torch.float32))
