"""The paper's dataset layout (Active-Event-Stereo real, RealSense-Event-Sim) and network padding.

Layout (DESIGN §3)::

    <root>/<split>/<sequence>/left_event_npys_corrected/<k>.npy    # structured x, y, p
    <root>/<split>/<sequence>/right_event_npys_corrected/<k>.npy
    <root>/<split>/<sequence>/depth_npys_corrected/<k>.npy         # depth, 0 / ≤ 0.05 invalid

Split lists (``train_event_npys.txt`` …) hold one sample a line, ``left right [depth]``,
paths relative to the dataset root. Depth becomes disparity with the published
f·B: real ``340.608 · 59.428 / depth_mm`` (depth ≤ 0.05 invalid), sim
``638.06 · 0.049938 / depth_m`` (depth > 0). Event files carry no usable
timestamps: their events get t = 0 unless the file has a ``t`` field.

Real frames (346×260) are zero-padded on top and right to 352×272 for the
network; :func:`pad_to_network` / :func:`unpad` are the one place that does it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._atomic import atomic_output, check_target
from .._errors import EventFormatError, ShapeError
from .._natural_sort import natural_key
from ..events import EventStream
from ._errors import RecordingError, StorageError, where
from ._text import check_declared_sizes

NETWORK_SIZE = (352, 272)  #: (width, height) the real data is padded to


@dataclass(frozen=True)
class PaperVariant:
    """Constants of one of the paper's datasets.

    Attributes
    ----------
    focal_px : float
        Rectified focal length in pixels.
    baseline : float
        Baseline in the depth files' unit (mm for real, m for sim).
    depth_unit : str
        ``"mm"`` or ``"m"``.
    min_depth : float
        Depths ≤ this are invalid.
    width, height : int
        Sensor size of the event files.
    """

    name: str
    focal_px: float
    baseline: float
    depth_unit: str
    min_depth: float
    width: int
    height: int

    def __post_init__(self):
        if self.focal_px <= 0 or self.baseline <= 0:
            raise RecordingError(f"PaperVariant {self.name!r}: focal_px and baseline must be positive")
        if self.depth_unit not in ("mm", "m"):
            raise RecordingError(f"PaperVariant {self.name!r}: depth_unit must be 'mm' or 'm', got {self.depth_unit!r}")
        if self.min_depth < 0 or self.width <= 0 or self.height <= 0:
            raise RecordingError(f"PaperVariant {self.name!r}: min_depth must be ≥ 0 and the size positive")


#: Active-Event-Stereo (two DAVIS346): f = 340.608 px, B = 59.428 mm, depth in mm, ≤ 0.05 invalid.
REAL = PaperVariant("real", 340.608, 59.428, "mm", 0.05, 346, 260)
#: RealSense-Event-Sim (D435i IR pair through v2e): f = 638.06 px, B = 0.049938 m, depth in m.
SIM = PaperVariant("sim", 638.06, 0.049938, "m", 0.0, 640, 480)
VARIANTS = {"real": REAL, "sim": SIM}


def _variant(variant) -> PaperVariant:
    if isinstance(variant, PaperVariant):
        return variant
    if variant not in VARIANTS:
        raise RecordingError(f"variant must be 'real', 'sim' or a PaperVariant, got {variant!r}")
    return VARIANTS[variant]


def paper_depth_to_disparity(depth, variant="real") -> np.ndarray:
    """Depth file values -> float32 disparity in px (NaN invalid), ``f·B / depth``.

    Parameters
    ----------
    depth : ndarray, shape (H, W)
        Depth in the variant's unit (real: mm, sim: m).
    variant : {"real", "sim"} or PaperVariant
    """
    v = _variant(variant)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ShapeError(f"depth: expected [H, W], found shape {d.shape}")
    valid = np.isfinite(d) & (d > v.min_depth)
    out = np.full(d.shape, np.nan, dtype=np.float32)
    out[valid] = (v.focal_px * v.baseline / d[valid]).astype(np.float32)
    return out


# ---------------------------------------------------------------------------------------- padding
def _pads(shape, height: int, width: int):
    h, w = shape[-2], shape[-1]
    if h > height or w > width:
        raise ShapeError(f"image of size {h}x{w} (H x W) is larger than the network size {height}x{width}")
    return height - h, width - w


def pad_to_network(img, *, height: int = NETWORK_SIZE[1], width: int = NETWORK_SIZE[0], fill: float = 0.0):
    """Pad the last two axes to ``height × width`` with ``fill`` on the top and the right.

    Works for NumPy arrays and torch tensors of shape ``[..., H, W]`` (e.g. ``[H, W]``,
    ``[C, H, W]``, ``[B, C, H, W]``); the input is not modified. The public code pads
    346×260 to 352×272 this way (12 rows on top, 6 columns on the right).

    Returns
    -------
    padded : same type, shape ``[..., height, width]``
    """
    if getattr(img, "ndim", 0) < 2:
        raise ShapeError(f"img: expected an array of rank ≥ 2 ([..., H, W]), found {type(img).__name__}")
    top, right = _pads(tuple(img.shape), height, width)
    if type(img).__module__.startswith("torch"):
        import torch.nn.functional as F

        return F.pad(img, (0, right, top, 0), value=fill)
    arr = np.asarray(img)
    out = np.full(arr.shape[:-2] + (height, width), fill, dtype=_pad_dtype(arr.dtype, fill))
    out[..., top:, : arr.shape[-1]] = arr
    return out


def _pad_dtype(dtype: np.dtype, fill: float) -> np.dtype:
    """Keep ``dtype`` when it holds ``fill`` exactly (0 in uint8, NaN in float32), else widen to float."""
    if np.can_cast(np.min_scalar_type(fill), dtype, casting="safe") or (dtype.kind == "f" and not np.isfinite(fill)):
        return dtype
    if dtype.kind in "iub" and float(fill).is_integer() and np.iinfo(dtype if dtype.kind != "b" else np.uint8).min \
            <= fill <= np.iinfo(dtype if dtype.kind != "b" else np.uint8).max:
        return dtype
    return np.result_type(dtype, np.float32)


def unpad(img, shape: tuple[int, int]):
    """Undo :func:`pad_to_network`: keep the bottom-left ``shape = (H, W)`` of the last two axes."""
    h, w = int(shape[0]), int(shape[1])
    H, W = img.shape[-2], img.shape[-1]
    if h > H or w > W:
        raise ShapeError(f"unpad: target {h}x{w} is larger than the padded {H}x{W}")
    return img[..., H - h:, :w]


# ---------------------------------------------------------------------------------------- files
def _load_npy(path: Path, what: str, *, allow_pickle: bool) -> np.ndarray:
    """``np.load`` of one ``.npy`` after checking its declared size; failures as :class:`RecordingError`."""
    try:
        with open(path, "rb") as fh:
            check_declared_sizes(fh, path)
            return np.load(fh, allow_pickle=allow_pickle)
    except RecordingError:
        raise
    except (ValueError, OSError, EOFError, SyntaxError) as exc:
        hint = " (object arrays need allow_pickle=True; only for files you trust)" if "pickle" in str(exc) else ""
        raise RecordingError(f"{where(path)}cannot load the {what}{hint}: {exc}") from None


def read_paper_events(path, variant="real", *, allow_pickle: bool = False) -> EventStream:
    """One per-sample event ``.npy`` (fields x, y, p; t = 0 unless a ``t`` field exists)."""
    v = _variant(variant)
    path = Path(path)
    arr = _load_npy(path, "event array", allow_pickle=allow_pickle)
    if arr.dtype == object:
        arr = np.asarray(arr.item() if arr.ndim == 0 else arr.tolist())
    if not arr.dtype.names or not {"x", "y", "p"} <= set(arr.dtype.names):
        raise RecordingError(f"{where(path)}expected a structured array with fields x, y, p; found {arr.dtype}")
    n = arr.shape[0] if arr.ndim == 1 else -1
    if n < 0:
        raise RecordingError(f"{where(path)}event array must be 1-D, found shape {arr.shape}")
    t = arr["t"] if "t" in arr.dtype.names else np.zeros(n, dtype=np.int64)
    p = np.asarray(arr["p"])
    polarity = "pm1" if p.dtype.kind in "if" and p.size and p.min() < 0 else ("bool" if p.dtype == np.bool_ else "01")
    try:
        return EventStream.from_arrays(x=arr["x"], y=arr["y"], t=t, p=p, width=v.width, height=v.height,
                                       polarity=polarity, source=str(path))
    except EventFormatError as exc:  # the container's message already names the file
        raise RecordingError(str(exc)) from None


def read_paper_disparity(path, variant="real") -> np.ndarray:
    """A depth ``.npy`` converted to float32 disparity (NaN invalid), shape (H, W)."""
    path = Path(path)
    depth = _load_npy(path, "depth array", allow_pickle=False)
    if depth.dtype.kind not in "iuf" or depth.ndim != 2:
        raise RecordingError(f"{where(path)}depth must be a numeric [H, W] array, found {depth.dtype} {depth.shape}")
    v = _variant(variant)
    if depth.shape != (v.height, v.width):
        raise RecordingError(f"{where(path)}depth shape {depth.shape} differs from the {v.name} sensor "
                             f"({v.height}, {v.width})")
    return paper_depth_to_disparity(depth, v)


def read_split_list(path) -> list[tuple[str, str, str | None]]:
    """Samples of a split list: ``(left, right, depth or None)`` per non-empty line."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{where(path)}no such split list")
    out = []
    for k, line in enumerate(path.read_text().splitlines()):
        toks = line.split()
        if not toks:
            continue
        if len(toks) not in (2, 3):
            raise RecordingError(f"{where(path)}line {k + 1}: expected 'left right [depth]', found {len(toks)} fields")
        out.append((toks[0], toks[1], toks[2] if len(toks) == 3 else None))
    if not out:
        raise RecordingError(f"{where(path)}split list is empty")
    if len({s[2] is None for s in out}) != 1:
        raise RecordingError(f"{where(path)}some lines have a depth file and some do not")
    return out


class PaperDataset:
    """Samples of the paper's dataset: ``{"left", "right": EventStream, "disparity", "name", "index"}``.

    Parameters
    ----------
    root : path-like
        Dataset root (split-list paths are relative to it).
    samples : list of (left, right, depth or None)
        Relative paths; see :meth:`from_split_list` and :meth:`from_folders`.
    variant : {"real", "sim"} or PaperVariant
    """

    def __init__(self, root, samples, variant="real", *, allow_pickle: bool = False):
        self.root = Path(root)
        self.variant = _variant(variant)
        self.samples = list(samples)
        self._allow_pickle = allow_pickle

    @classmethod
    def from_split_list(cls, root, split_list, variant="real", **kw) -> "PaperDataset":
        """Samples named by a split list such as ``train_event_npys.txt``."""
        return cls(root, read_split_list(split_list), variant, **kw)

    @classmethod
    def from_folders(cls, root, split: str, variant="real", **kw) -> "PaperDataset":
        """Samples found under ``<root>/<split>/<seq>/*_npys_corrected/`` (paired by file name)."""
        root = Path(root)
        base = root / split
        if not base.is_dir():
            raise RecordingError(f"{where(base)}no such split folder")
        samples = []
        for seq in sorted(p for p in base.iterdir() if p.is_dir()):
            left_dir, right_dir = seq / "left_event_npys_corrected", seq / "right_event_npys_corrected"
            depth_dir = seq / "depth_npys_corrected"
            if not left_dir.is_dir():
                continue
            if not right_dir.is_dir():
                raise RecordingError(f"{where(seq)}has left_event_npys_corrected but no right_event_npys_corrected")
            for left in sorted(left_dir.glob("*.npy"), key=natural_key):
                right = right_dir / left.name
                if not right.is_file():
                    raise RecordingError(f"{where(right)}missing (pair of {left.name})")
                depth = depth_dir / left.name
                samples.append((str(left.relative_to(root)), str(right.relative_to(root)),
                                str(depth.relative_to(root)) if depth.is_file() else None))
        if not samples:
            raise RecordingError(f"{where(base)}no <seq>/left_event_npys_corrected/*.npy found")
        return cls(root, samples, variant, **kw)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        n = len(self.samples)
        if not isinstance(i, (int, np.integer)) or not -n <= i < n:
            raise IndexError(f"sample index {i!r} out of range for {n} samples")
        left, right, depth = self.samples[int(i)]
        return {
            "index": int(i) % n,
            "name": left,
            "left": read_paper_events(self.root / left, self.variant, allow_pickle=self._allow_pickle),
            "right": read_paper_events(self.root / right, self.variant, allow_pickle=self._allow_pickle),
            "disparity": None if depth is None else read_paper_disparity(self.root / depth, self.variant),
        }

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]


def write_paper_sample(folder, name: str, left: EventStream, right: EventStream, depth=None, *,
                       overwrite: bool = False) -> None:
    """Write one sample in the paper's layout under ``folder`` (a sequence folder): x, y, p (+ t) .npy files.

    Each file is written under a temporary name and renamed into place; existing files of the
    sample are replaced only with ``overwrite=True``.
    """
    folder = Path(folder)
    arrays = {}
    for sub, s in (("left_event_npys_corrected", left), ("right_event_npys_corrected", right)):
        if not isinstance(s, EventStream):
            raise RecordingError(f"write_paper_sample: {sub[:5]} must be an EventStream")
        arr = np.empty(len(s), dtype=[("x", "<u2"), ("y", "<u2"), ("p", "u1"), ("t", "<i8")])
        arr["x"], arr["y"], arr["p"], arr["t"] = s.x, s.y, s.p, s.t
        arrays[sub] = arr
    if depth is not None:
        d = np.asarray(depth)
        if d.ndim != 2:
            raise ShapeError(f"depth: expected [H, W], found shape {d.shape}")
        arrays["depth_npys_corrected"] = d
    for sub in arrays:
        check_target(folder / sub / f"{name}.npy", overwrite, RecordingError)
    for sub, arr in arrays.items():
        (folder / sub).mkdir(parents=True, exist_ok=True)
        with atomic_output(folder / sub / f"{name}.npy", overwrite=overwrite, error=RecordingError,
                           storage=StorageError) as tmp, open(tmp, "wb") as fh:
            np.save(fh, arr)
