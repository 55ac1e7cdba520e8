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
        """Write ``<folder>/<sequence>__<index>.png`` for every collected label.

        Panels: left events, ground truth, a disparity colour bar (px; black = no answer / no ground truth),
        then per method its disparity and its KITTI error map (blue small, red a D1 outlier, grey = valid
        ground truth the method left unanswered, black = no ground truth), at most 6 panels per row.
        """
        from ..viz import colorbar, colorize_disparity, error_map, save_panel

        paths = []
        for (sequence, index), cell in sorted(self._cells.items()):
            gt = cell["gt"]
            finite = gt[np.isfinite(gt)]
            max_disp = float(np.percentile(finite, 99)) * 1.1 if finite.size else 64.0
            height = cell["events"].shape[0]
            panels = [{"image": cell["events"], "title": "left events"},
                      {"image": colorize_disparity(gt, max_disp=max_disp), "title": "ground truth (black: none)"},
                      {"image": colorbar(max_disp=max_disp, height_px=height, width_px=72), "title": "px"}]
            for name, pred in cell["preds"].items():
                panels.append({"image": colorize_disparity(pred, max_disp=max_disp), "title": name})
                panels.append({"image": error_map(pred, gt), "title": f"{name} error (grey: no answer)"})
            path = self.folder / f"{sequence.replace('/', '__')}__{index:06d}.png"
            paths.append(save_panel(path, panels, ncols=min(6, len(panels))))
        return paths
