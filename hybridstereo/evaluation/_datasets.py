"""Find the sequences of a dataset folder, in our layout (DESIGN §3) or the paper's."""

from __future__ import annotations

import json
import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from .._natural_sort import natural_key
from ..io import RecordingError
from ..io.dataset import open_sequence

#: Label period (µs) given to the paper's samples: one sample is one bin (DESIGN §2: 1/15 s real, 1/20 s sim).
PAPER_PERIOD_US = {"real": 66_667, "sim": 50_000}
_PAPER_DIRS = ("left_event_npys_corrected", "right_event_npys_corrected", "depth_npys_corrected")


def _is_sequence(path: Path) -> bool:
    return (path / "events" / "left" / "events.h5").is_file()


def _is_paper_sequence(path: Path) -> bool:
    return (path / _PAPER_DIRS[0]).is_dir()


class PaperSequence:
    """One sequence of the paper's dataset (per-sample ``.npy``) as a recording the evaluation reads.

    The files carry no usable timestamps, so the samples, in natural file order, are laid end to end
    as consecutive bins of ``period_us``: sample ``k`` occupies ``[k·P, (k+1)·P)`` and its label time
    is ``(k+1)·P`` (the bin *ending* at the label, DESIGN §2). Consecutive samples therefore serve as
    the history bins of temporal methods (as the public code feeds neighbouring samples to
    ActiveEventNet+). Events without timestamps (or all with one) are put at the bin's start; a ``t``
    field is kept relative to the sample's first event, compressed linearly into the bin when it spans
    more than ``P``. Samples without a depth file still give events but no label. Disparity comes
    from depth with the published f·B of the variant (:func:`hybridstereo.io.paper.read_paper_disparity`),
    at the sensor's own size (346×260 real); the networks pad to 352×272 themselves.

    Parameters
    ----------
    root : path
        Folder the sample paths are relative to.
    samples : list of (left, right, depth or None)
    variant : {"real", "sim"} or PaperVariant
    period_us : int, optional
        Default :data:`PAPER_PERIOD_US` of the variant.
    meta : dict, optional
    """

    def __init__(self, root, samples, variant="real", *, period_us: int | None = None, meta: dict | None = None,
                 cache_samples: int = 16):
        from ..io.paper import PaperDataset

        self._data = PaperDataset(root, samples, variant)
        self.variant = self._data.variant
        self.period_us = int(period_us or PAPER_PERIOD_US.get(self.variant.name, 66_667))
        if self.period_us <= 0:
            raise RecordingError(f"period_us must be positive, got {self.period_us}")
        self._labelled = np.array([k for k, s in enumerate(self._data.samples) if s[2] is not None], dtype=np.int64)
        self.meta = {"dataset": "paper", "variant": self.variant.name, **(meta or {})}
        self._cache: OrderedDict = OrderedDict()
        self._cache_samples = int(cache_samples)

    @property
    def label_times_us(self) -> np.ndarray:
        """End time (µs) of each labelled sample's bin."""
        return (self._labelled + 1) * self.period_us

    @property
    def sensor_size(self) -> tuple[int, int]:
        return self.variant.width, self.variant.height

    def __len__(self) -> int:
        return int(self._labelled.size)

    def _sample_events(self, camera: str, k: int):
        from ..io.paper import read_paper_events

        key = (camera, k)
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        rel = self._data.samples[k][0 if camera == "left" else 1]
        stream = read_paper_events(self._data.root / rel, self.variant)
        t = stream.t
        offset = t - t.min() if t.size else t
        span = int(offset.max()) if t.size else 0
        if span >= self.period_us:
            offset = (offset.astype(np.float64) * ((self.period_us - 1) / span)).astype(np.int64)
        events = stream.events.copy()
        events["t"] = k * self.period_us + offset
        from ..events import EventStream

        out = EventStream.from_structured(events, stream.width, stream.height, source=str(self._data.root / rel))
        self._cache[key] = out
        while len(self._cache) > self._cache_samples:
            self._cache.popitem(last=False)
        return out

    def events(self, camera: str, start_us: int | None = None, end_us: int | None = None):
        """Events of ``camera`` (``"left"``/``"right"``) in ``[start_us, end_us)`` on the sample time base."""
        from ..events import EventStream

        if camera not in ("left", "right"):
            raise RecordingError(f"camera must be 'left' or 'right' in the paper's layout, got {camera!r}")
        n = len(self._data.samples)
        start = 0 if start_us is None else int(start_us)
        end = n * self.period_us if end_us is None else int(end_us)
        k0, k1 = max(0, start // self.period_us), min(n - 1, math.ceil(end / self.period_us) - 1)
        streams = [self._sample_events(camera, k) for k in range(k0, k1 + 1)]
        if not streams:
            return EventStream.empty(self.variant.width, self.variant.height)
        return EventStream.concatenate(streams).window(start, end)

    def disparity(self, i: int) -> np.ndarray:
        """Ground-truth disparity of label ``i`` (float32 px, NaN invalid)."""
        from ..io.paper import read_paper_disparity

        k = int(self._labelled[i])
        return read_paper_disparity(self._data.root / self._data.samples[k][2], self.variant)

    def close(self) -> None:
        self._cache.clear()


def _paper_folder_samples(seq: Path) -> list[tuple[str, str, str | None]]:
    left_dir, right_dir, depth_dir = (seq / d for d in _PAPER_DIRS)
    if not right_dir.is_dir():
        raise RecordingError(f"{seq}: has {_PAPER_DIRS[0]} but no {_PAPER_DIRS[1]}")
    samples = []
    for left in sorted(left_dir.glob("*.npy"), key=natural_key):
        right = right_dir / left.name
        if not right.is_file():
            raise RecordingError(f"{right}: missing (pair of {left.name})")
        depth = depth_dir / left.name
        samples.append((str(left.relative_to(seq)), str(right.relative_to(seq)),
                        str(depth.relative_to(seq)) if depth.is_file() else None))
    return samples


def _detect_variant(root: Path, samples, variant):
    from ..io.paper import VARIANTS

    if variant is not None:
        return variant
    for _, _, depth in samples:
        if depth is None:
            continue
        try:
            shape = np.load(root / depth, mmap_mode="r", allow_pickle=False).shape
        except (ValueError, OSError) as exc:
            raise RecordingError(f"{root / depth}: cannot load the depth array: {exc}") from None
        for name, v in VARIANTS.items():
            if shape == (v.height, v.width):
                return name
        raise RecordingError(f"{root / depth}: depth shape {shape} is neither the real (260, 346) nor the sim "
                             "(480, 640) sensor of the paper's dataset; pass paper_variant (--paper-variant)")
    return "real"


def _split_list(root: Path, split: str | None) -> Path | None:
    if split is None:
        return None
    path = root / f"{split}_event_npys.txt"
    return path if path.is_file() else None


def _paper_sequences(root: Path, split: str | None, variant, period_us):
    """``(name, meta, opener)`` of the paper's layout under ``root``, or [] when it is not that layout."""
    from ..io.paper import read_split_list

    groups: dict[str, tuple[Path, list]] = {}
    listed = _split_list(root, split)
    if listed is not None:  # the split list names the samples, paths relative to the root
        for left, right, depth in read_split_list(listed):
            seq = str(Path(left).parent.parent)
            groups.setdefault(seq, (root, []))[1].append((left, right, depth))
    elif _is_paper_sequence(root):
        groups[root.name] = (root, _paper_folder_samples(root))
    else:
        base = root / split if split is not None and (root / split).is_dir() else root
        prefix = f"{split}/" if base is not root else ""
        for seq in sorted(p for p in base.iterdir() if p.is_dir() and _is_paper_sequence(p)):
            groups[prefix + seq.name] = (seq, _paper_folder_samples(seq))
    out = []
    for name, (where, samples) in groups.items():
        if not any(s[2] is not None for s in samples):
            continue  # nothing to score (no depth files)
        v = _detect_variant(where, samples, variant)

        def opener(where=where, samples=samples, v=v):
            return PaperSequence(where, samples, v, period_us=period_us)

        out.append((name, {"dataset": "paper", "variant": v if isinstance(v, str) else v.name}, opener))
    return out


def find_sequences(data_dir, *, split: str | None = "test", paper_variant=None,
                   paper_period_us: int | None = None) -> list[tuple[str, dict, object]]:
    """List ``(name, meta, opener)`` for every sequence under ``data_dir``.

    ``data_dir`` may be one sequence folder, a folder of sequences, or a dataset
    root with ``train/ val/ test/`` sub-folders (then only ``split`` is used).
    Names are ``<split>/<sequence>`` where a split exists. ``opener()`` opens the
    recording when it is needed.

    Two layouts are recognised. Ours (DESIGN §3, ``events/left/events.h5`` per sequence) and the
    paper's (``<seq>/left_event_npys_corrected/<k>.npy``, ``right_…``, ``depth_npys_corrected``;
    or a split list ``<root>/<split>_event_npys.txt`` of ``left right depth`` lines relative to the
    root, whose samples are grouped by sequence folder in the listed order). Paper sequences open as
    :class:`PaperSequence` (one sample = one bin of ``paper_period_us``).

    Parameters
    ----------
    paper_variant : {"real", "sim"}, optional
        Constants of the paper's dataset (f·B, depth unit); None detects it from the depth shape.
    paper_period_us : int, optional
        Bin length given to each paper sample; None = :data:`PAPER_PERIOD_US` of the variant.

    Raises
    ------
    RecordingError
        Nothing under ``data_dir`` looks like a sequence.
    """
    root = Path(data_dir)
    if not root.is_dir():
        raise RecordingError(f"{root}: no such dataset folder")
    if _is_sequence(root):
        candidates = [(root.name, root)]
    else:
        base = root / split if split is not None and (root / split).is_dir() else root
        prefix = f"{split}/" if base is not root else ""
        candidates = [(prefix + p.name, p) for p in sorted(base.iterdir()) if p.is_dir() and _is_sequence(p)]
    if not candidates:
        paper = _paper_sequences(root, split, paper_variant, paper_period_us)
        if paper:
            return paper
        where = f"{root}/{split}" if split is not None and (root / split).is_dir() else str(root)
        raise RecordingError(
            f"{where}: no sequence found (expected folders with events/left/events.h5, "
            "as written by `hybridstereo simulate`, or the paper's <seq>/left_event_npys_corrected/*.npy "
            "with depth_npys_corrected/*.npy)"
        )
    out = []
    for name, path in candidates:
        meta_path = path / "meta.json"
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        out.append((name, meta, lambda path=path: open_sequence(path)))
    return out
