"""Find the sequences of a dataset folder, in our layout (DESIGN §3) or the paper's."""

from __future__ import annotations

import json
from pathlib import Path

from ..io import RecordingError
from ..io.dataset import open_sequence


def _is_sequence(path: Path) -> bool:
    return (path / "events" / "left" / "events.h5").is_file()


def find_sequences(data_dir, *, split: str | None = "test") -> list[tuple[str, dict, object]]:
    """List ``(name, meta, opener)`` for every sequence under ``data_dir``.

    ``data_dir`` may be one sequence folder, a folder of sequences, or a dataset
    root with ``train/ val/ test/`` sub-folders (then only ``split`` is used).
    Names are ``<split>/<sequence>`` where a split exists. ``opener()`` opens the
    recording when it is needed.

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
        where = f"{root}/{split}" if split is not None and (root / split).is_dir() else str(root)
        raise RecordingError(
            f"{where}: no sequence found (expected folders with events/left/events.h5, "
            "as written by `hybridstereo simulate`)"
        )
    out = []
    for name, path in candidates:
        meta_path = path / "meta.json"
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        out.append((name, meta, lambda path=path: open_sequence(path)))
    return out
