"""Side-by-side figures of chosen labels: event image, ground truth, each method and its errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class FigureCollector:
    """Collects predictions of chosen label indices; :meth:`write` saves one PNG per label.

    Use as the runner's ``on_prediction`` callback.
    """

    def __init__(self, folder, label_indices):
        self.folder = Path(folder)
        self.label_indices = set(int(i) for i in label_indices)
        self._cells: dict[tuple[str, int], dict] = {}

    def __call__(self, sequence: str, method, index: int, recording, pred: np.ndarray) -> None:
        if index not in self.label_indices:
            return
        cell = self._cells.get((sequence, index))
        if cell is None:
            from ..representations import count_image
            from ..viz import colorize_events

            t = int(recording.label_times_us[index])
            window = int(np.median(np.diff(recording.label_times_us))) if len(recording) > 1 else t
            events = colorize_events(count_image(recording.events("left", max(0, t - window), t)))
            cell = {"events": events, "gt": recording.disparity(index), "preds": {}}
            self._cells[(sequence, index)] = cell
        cell["preds"][method.name] = pred

    def write(self) -> list[Path]:
        """Write ``<folder>/<sequence>__<index>.png`` for every collected label."""
        from ..viz import colorize_disparity, error_map, save_panel

        paths = []
        for (sequence, index), cell in sorted(self._cells.items()):
            gt = cell["gt"]
            finite = gt[np.isfinite(gt)]
            max_disp = float(np.percentile(finite, 99)) * 1.1 if finite.size else 64.0
            row1 = [{"image": cell["events"], "title": "left events"},
                    {"image": colorize_disparity(gt, max_disp=max_disp), "title": "ground truth"}]
            row2 = []
            for name, pred in cell["preds"].items():
                row1.append({"image": colorize_disparity(pred, max_disp=max_disp), "title": name})
                row2.append({"image": error_map(pred, gt), "title": f"{name} error"})
            blank = np.full_like(cell["events"], 255)
            images = row1 + [{"image": blank, "title": ""}] * 2 + row2
            path = self.folder / f"{sequence.replace('/', '__')}__{index:06d}.png"
            paths.append(save_panel(path, images, ncols=len(row1)))
        return paths
