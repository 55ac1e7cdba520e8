"""Training data: representations precomputed once per split into memory-mapped ``.npy`` files.

``precompute_split(dataset_root, split, cache_dir, ...)`` reads every sequence of
``dataset_root/<split>/`` (the layout of ``hybridstereo simulate-dataset``, DESIGN §3) through
:func:`hybridstereo.io.dataset.open_sequence` and writes ``cache_dir/<split>/``:

``left.npy``, ``right.npy``
    ``[N, T, H, W]`` uint8 class codes for the paper image (0 white, 1 ON red, 2 OFF blue) — 12× smaller
    than the float image and expanded on load — or ``[N, T, C, H, W]`` float16 for any other
    representation of :mod:`hybridstereo.representations`.
``disparity.npy``
    ``[N, H, W]`` float32, NaN invalid.
``index.json``
    The settings, and per sample its sequence and label time.

Each sample's T bins end at ``t, t − window_us, …`` and come from its own sequence; labels whose
first bin would start before the window of the sequence's first label are skipped (with T = 1 every
label is kept), so no temporal window ever crosses a sequence boundary. Loading is a memory-map slice: it never stalls a training step.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np
import torch

from ._errors import ModelSettingsError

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


def _paper_palette():
    from ..representations import IMAGENET_MEAN, IMAGENET_STD

    mean, std = np.asarray(IMAGENET_MEAN, np.float32), np.asarray(IMAGENET_STD, np.float32)
    return torch.from_numpy((_PAPER_PALETTE_RGB - mean) / std)  # [3 codes, 3 channels]


def _paper_codes(stream, ends, window_us):
    from ..representations import paper_image

    img = paper_image(stream, times_us=ends, window_us=window_us, normalize=False)  # [N, 3, H, W] in {0, 1}
    return np.where(img[:, 1] > 0.5, 0, np.where(img[:, 2] > 0.5, 2, 1)).astype(np.uint8)


def _representation(name, stream, ends, window_us):
    from .. import representations

    fn = getattr(representations, name, None)
    if fn is None or name.startswith("_") or not callable(fn):
        raise ModelSettingsError(f"representation {name!r} is not a function of hybridstereo.representations")
    out = np.asarray(fn(stream, times_us=ends, window_us=window_us), dtype=np.float32)
    return (out[:, None] if out.ndim == 3 else out).astype(np.float16)


def precompute_split(dataset_root, split: str, cache_dir, *, window_us: int, num_bins: int = 1,
                     representation: str = "paper_image") -> Path:
    """Precompute ``dataset_root/<split>`` into ``cache_dir/<split>`` (skipped when already complete).

    Returns
    -------
    path : Path
        The split's cache folder.
    """
    with keep_torch_threads():
        return _precompute_split(dataset_root, split, cache_dir, window_us=window_us, num_bins=num_bins,
                                 representation=representation)


def _precompute_split(dataset_root, split, cache_dir, *, window_us, num_bins, representation):
    src = Path(dataset_root) / split
    out = Path(cache_dir) / split
    settings = {"window_us": int(window_us), "num_bins": int(num_bins), "representation": representation}
    index_path = out / "index.json"
    if index_path.is_file() and json.loads(index_path.read_text())["settings"] == settings:
        return out  # a complete cache needs neither the dataset nor its readers (h5py, OpenCV)
    from ..io.dataset import open_sequence

    sequences = sorted(p for p in src.iterdir() if p.is_dir() and not p.name.startswith(".")) if src.is_dir() else []
    if not sequences:
        raise FileNotFoundError(f"{src}: no sequence folders (write a dataset with `hybridstereo simulate-dataset`)")
    lefts, rights, disps, samples = [], [], [], []
    for seq_dir in sequences:
        seq = open_sequence(seq_dir)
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
    out.mkdir(parents=True, exist_ok=True)
    for name, parts in (("left", lefts), ("right", rights), ("disparity", disps)):
        tmp = out / f".{name}.tmp.npy"
        np.save(tmp, np.concatenate(parts))
        tmp.replace(out / f"{name}.npy")
    index_path.write_text(json.dumps({"settings": settings, "samples": samples}))
    return out


class CachedSplit:
    """Memory-mapped samples of one precomputed split.

    ``sample(i, crop=(h, w) or None, offset=(y0, x0))`` returns ``left``, ``right``
    (``[T, C, h, w]`` float32, the network's input) and ``disparity`` (``[h, w]`` float32, NaN invalid).
    """

    def __init__(self, folder):
        folder = Path(folder)
        with keep_torch_threads():
            self._palette = _paper_palette()
        index = json.loads((folder / "index.json").read_text())
        self.settings = index["settings"]
        self.samples = index["samples"]
        self.left = np.load(folder / "left.npy", mmap_mode="r")
        self.right = np.load(folder / "right.npy", mmap_mode="r")
        self.disparity = np.load(folder / "disparity.npy", mmap_mode="r")
        self.paper = self.settings["representation"] == "paper_image"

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
        t = torch.from_numpy(np.array(codes))  # a writable copy of the memory-mapped slice
        if self.paper:
            return self._palette[t.long()].permute(0, 3, 1, 2).contiguous()  # [T, H, W] -> [T, 3, H, W]
        return t.float()

    def sample(self, i: int, *, crop=None, offset=(0, 0)):
        y0, x0 = offset
        h, w = crop if crop is not None else self.size
        window = (..., slice(y0, y0 + h), slice(x0, x0 + w))
        return (self._decode(self.left[i][window]), self._decode(self.right[i][window]),
                torch.from_numpy(np.array(self.disparity[i][window], dtype=np.float32)))
