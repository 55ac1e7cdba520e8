"""Real classical seeds for the seeded network's training: a matcher's answers precomputed per cached sample.

Simulated seeds (:mod:`._seeds`) teach the network a generic matcher; the one it refines at inference
is census_pattern (or census, SGBM), whose habits differ: sub-pixel where it answers, wide empty
regions, its own confidence. :func:`precompute_seeds` runs the matcher exactly as ``eval`` and
``predict`` run it (:func:`~._guidance.classical_hints`, the sequence's known projector frequency,
the 0.5 s of history census_pattern's phase estimate needs) at every label of a split cache
(:mod:`._data`) and stores, next to it, ``seeds-<method>-d<max_disp>/``:

``seed.npy``, ``confidence.npy``
    ``[N, H, W]`` float32, sample ``i`` of the split cache; NaN where the matcher gives no answer.
``index.json``
    The method, ``max_disp`` and the cached samples' (sequence, label time) it was computed for.

:class:`CachedSeeds` memory-maps them and crops like :meth:`~._data.CachedSplit.codes`.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ._data import keep_torch_threads
from ._errors import ModelSettingsError

log = logging.getLogger("hybridstereo.train")

#: Matchers whose answers can seed training (``"simulated"`` draws seeds from the ground truth instead).
SEED_METHODS = ("simulated", "census_pattern", "census", "sgbm")

#: Events read before each bin: census_pattern estimates the projector phase from the 0.5 s before a bin's end.
HISTORY_US = 500_000


def seed_folder(split_cache, method: str, max_disp: int) -> Path:
    """Where :func:`precompute_seeds` writes the seeds of ``method`` for ``split_cache``."""
    return Path(split_cache) / f"seeds-{method}-d{int(max_disp)}"


def precompute_seeds(dataset_root, split: str, split_cache, *, method: str, max_disp: int) -> Path:
    """Compute ``method``'s disparity and confidence at every sample of ``split_cache`` (skipped when complete).

    Parameters
    ----------
    dataset_root : path
        The dataset the cache was made from (``dataset_root/<split>/<sequence>``).
    split_cache : path
        The split's cache folder (``index.json`` lists its samples: sequence and label time).
    method : {"census_pattern", "census", "sgbm"}
    max_disp : int
        The matcher's search range (px).

    Returns
    -------
    path : Path
        The seed folder (:func:`seed_folder`).
    """
    if method not in SEED_METHODS[1:]:
        raise ModelSettingsError(f"seed method must be one of {SEED_METHODS[1:]} to precompute, got {method!r}")
    split_cache = Path(split_cache)
    index = json.loads((split_cache / "index.json").read_text())
    samples, window_us = index["samples"], int(index["settings"]["window_us"])
    out = seed_folder(split_cache, method, max_disp)
    wanted = {"method": method, "max_disp": int(max_disp), "window_us": window_us, "samples": samples}
    if (out / "index.json").is_file() and json.loads((out / "index.json").read_text()) == wanted:
        return out
    with keep_torch_threads():
        seeds, confidences = _compute(Path(dataset_root) / split, samples, window_us, method, int(max_disp))
    out.mkdir(parents=True, exist_ok=True)
    for name, values in (("seed", seeds), ("confidence", confidences)):
        tmp = out / f".{name}.tmp.npy"
        np.save(tmp, values)
        tmp.replace(out / f"{name}.npy")
    (out / "index.json").write_text(json.dumps(wanted))
    return out


def _compute(split_dir: Path, samples, window_us: int, method: str, max_disp: int):
    from ..io.dataset import open_sequence
    from ._guidance import classical_hints

    by_sequence: dict[str, list[int]] = {}
    for i, s in enumerate(samples):
        by_sequence.setdefault(s["sequence"], []).append(i)
    seeds = confidences = None
    for k, (name, ids) in enumerate(sorted(by_sequence.items())):
        log.info("seeds (%s) for %s (%d/%d)", method, name, k + 1, len(by_sequence))
        seq = open_sequence(split_dir / name)
        times = np.array([samples[i]["t_us"] for i in ids], dtype=np.int64)
        start = max(0, int(times.min()) - window_us - HISTORY_US)
        left, right = (seq.events(camera, start, int(times.max())) for camera in ("left", "right"))
        extra = {"f_mod": seq.meta.get("projector_frequency_hz")} if method == "census_pattern" else {}
        disp, conf = classical_hints(left, right, times, window_us, method=method, max_disp=max_disp, **extra)
        if seeds is None:
            seeds = np.full((len(samples), *disp.shape[1:]), np.nan, np.float32)
            confidences = np.full_like(seeds, np.nan)
        seeds[ids], confidences[ids] = disp, np.where(np.isfinite(disp), conf, np.nan)
    return seeds, confidences


class CachedSeeds:
    """Memory-mapped seeds of one split cache: ``crop(i, crop, offset)`` → ``(seed, confidence)`` ``[h, w]`` float32."""

    def __init__(self, folder):
        folder = Path(folder)
        self.method = json.loads((folder / "index.json").read_text())["method"]
        self.seed = np.load(folder / "seed.npy", mmap_mode="r")
        self.confidence = np.load(folder / "confidence.npy", mmap_mode="r")

    def __len__(self) -> int:
        return len(self.seed)

    def crop(self, i: int, *, crop=None, offset=(0, 0)) -> tuple[np.ndarray, np.ndarray]:
        y0, x0 = offset
        h, w = crop if crop is not None else self.seed.shape[1:]
        window = (slice(y0, y0 + h), slice(x0, x0 + w))
        return (np.array(self.seed[i][window], dtype=np.float32),
                np.array(self.confidence[i][window], dtype=np.float32))
