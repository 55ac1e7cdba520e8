"""Natural order of numbered sample files (``2.npy`` before ``10.npy``), shared by the readers and the evaluation."""

from __future__ import annotations

from pathlib import Path


def natural_key(path: Path) -> tuple[int, int, str]:
    """Sort key: files with an all-digit stem first, by number; then the others, by stem."""
    stem = Path(path).stem
    return (0, int(stem), "") if stem.isdigit() else (1, 0, stem)
