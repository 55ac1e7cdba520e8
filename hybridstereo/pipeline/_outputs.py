"""What a run writes: disparity / depth / confidence files, figures, a video, timestamps and run.json."""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

from ._errors import RunError

#: Largest depth a 16-bit millimetre PNG holds (m); deeper pixels are written as 0 (invalid).
MAX_PNG_DEPTH_M = 65.535
LEGEND = "black: no answer (no events there, or no reliable match)"


def depth_to_png_array(depth_m: np.ndarray) -> np.ndarray:
    """uint16 millimetres, 0 where the depth is invalid or beyond :data:`MAX_PNG_DEPTH_M`."""
    d = np.asarray(depth_m, dtype=np.float64)
    ok = np.isfinite(d) & (d > 0) & (d <= MAX_PNG_DEPTH_M)
    out = np.zeros(d.shape, dtype=np.uint16)
    out[ok] = np.clip(np.round(d[ok] * 1000.0), 1, 65535).astype(np.uint16)
    return out


def versions() -> dict:
    """Versions of Python, the library and the libraries a run used."""
    import cv2

    from .. import __version__

    out = {"hybridstereo": __version__, "python": platform.python_version(), "numpy": np.__version__,
           "opencv": cv2.__version__}
    for name in ("numba", "torch", "dv_processing"):
        module = sys.modules.get(name)
        if module is not None:
            out[name] = str(getattr(module, "__version__", "unknown"))
    return out


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=_json_default) + "\n")
    os.replace(tmp, path)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    return str(value)


def _legend_strip(width: int, text: str, height: int = 20) -> np.ndarray:
    import cv2

    strip = np.full((height, width, 3), 255, dtype=np.uint8)
    cv2.putText(strip, text, (4, height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return strip


def figure(events_left, frame, *, method: str, max_disp: float, max_depth_m: float) -> np.ndarray:
    """Events | disparity with a colour bar in px | depth with a colour bar in m (when there), and a legend.

    Returns
    -------
    image : ndarray, shape (H', W', 3), uint8 (RGB)
    """
    from ..viz import colorbar, colorize_disparity, colorize_events, make_panel

    h = frame.disparity.shape[0]
    bar_h = max(h, 16)

    def with_bar(image, top, unit, cmap):
        bar = colorbar(max_disp=top, min_disp=0.0, cmap=cmap, height_px=bar_h, width_px=max(56, 24), unit=unit)
        if image.shape[0] < bar_h:
            image = np.vstack([image, np.full((bar_h - image.shape[0],) + image.shape[1:], 255, np.uint8)])
        return np.hstack([image, bar])

    tiles = [{"image": colorize_events(events_left), "title": f"left events t={frame.t_us / 1e6:.3f} s"},
             {"image": with_bar(colorize_disparity(frame.disparity, max_disp=max_disp), max_disp, "px", "magma"),
              "title": f"disparity ({method}) {frame.density:.0%}"}]
    if frame.depth_m is not None:
        tiles.append({"image": with_bar(colorize_disparity(frame.depth_m, max_disp=max_depth_m, cmap="viridis"),
                                        max_depth_m, "m", "viridis"), "title": "depth (m)"})
    panel = make_panel(tiles)
    note = LEGEND + ("; less history than the method uses" if frame.short_history else "")
    return np.vstack([panel, _legend_strip(panel.shape[1], note)])


class _Video:
    """MP4 (mp4v) through cv2.VideoWriter, AVI (MJPG) where MP4 cannot be opened."""

    def __init__(self, folder: Path, fps: float):
        self.folder, self.fps = folder, max(float(fps), 1.0)
        self.writer = None
        self.path = None
        self.size = None

    def write(self, image: np.ndarray) -> None:
        import cv2

        if self.writer is None:
            self.size = (image.shape[1], image.shape[0])
            for name, codec in (("depth.mp4", "mp4v"), ("depth.avi", "MJPG")):
                writer = cv2.VideoWriter(str(self.folder / name), cv2.VideoWriter_fourcc(*codec), self.fps, self.size)
                if writer.isOpened():
                    self.writer, self.path = writer, self.folder / name
                    break
                writer.release()
            if self.writer is None:
                raise OSError(f"{self.folder}: OpenCV can write neither MP4 nor AVI here")
        if (image.shape[1], image.shape[0]) != self.size:
            raise RunError(f"video frames must keep one size {self.size}, got {(image.shape[1], image.shape[0])}")
        self.writer.write(np.ascontiguousarray(image[..., ::-1]))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()
            self.writer = None


class OutputWriter:
    """Writes each :class:`~hybridstereo.pipeline.DepthFrame` of a run under ``out_dir``.

    Layout: ``disparity/NNNNNN.png`` (KITTI/DSEC uint16, d·256, 0 = none), ``depth/NNNNNN.npy``
    (float32 m, NaN = none) and ``depth/NNNNNN.png`` (uint16 mm, 0 = none), ``confidence/NNNNNN.npy``,
    ``figures/NNNNNN.png``, ``depth.mp4`` (or ``.avi``), ``timestamps.txt`` (one output time in µs a
    line, recording time base) and ``run.json``.
    """

    def __init__(self, out_dir, pipeline, *, overwrite: bool = False, fps: float | None = None):
        self.out = Path(out_dir)
        if (self.out / "run.json").exists() and not overwrite:
            raise RunError(f"{self.out}: holds a run already (run.json); choose another folder or overwrite")
        self.out.mkdir(parents=True, exist_ok=True)
        self.pipeline = pipeline
        self.settings = pipeline.settings
        wanted = set(self.settings.outputs)
        if pipeline.rectified_calibration is None:
            wanted.discard("depth")
        if pipeline.method.confidence_run is None:
            wanted.discard("confidence")
        self.wanted = wanted
        for name in ("disparity", "depth", "confidence", "figures"):
            if name in wanted:
                (self.out / name).mkdir(exist_ok=True)
        period = self.settings.period_us
        self.video = _Video(self.out, fps or (1e6 / period if period else 10.0)) if "video" in wanted else None
        self._times = open(self.out / "timestamps.txt", "w")
        self._times.write(f"# output times in µs on the input's time base; absolute µs = t + {pipeline.t_offset_us}\n")
        self.records: list[dict] = []

    def write(self, frame) -> dict:
        from ..io.dataset import write_disparity_png

        k = frame.index
        files = {}
        if "disparity" in self.wanted:
            path = self.out / "disparity" / f"{k:06d}.png"
            write_disparity_png(path, np.where(frame.disparity <= 255.99, frame.disparity, np.nan).astype(np.float32))
            files["disparity"] = str(path.relative_to(self.out))
        if "depth" in self.wanted and frame.depth_m is not None:
            import cv2

            npy = self.out / "depth" / f"{k:06d}.npy"
            np.save(npy, frame.depth_m.astype(np.float32))
            png = self.out / "depth" / f"{k:06d}.png"
            if not cv2.imwrite(str(png), depth_to_png_array(frame.depth_m)):
                raise OSError(f"{png}: could not write PNG")
            files["depth"] = [str(npy.relative_to(self.out)), str(png.relative_to(self.out))]
        if "confidence" in self.wanted and frame.confidence is not None:
            path = self.out / "confidence" / f"{k:06d}.npy"
            np.save(path, frame.confidence.astype(np.float32))
            files["confidence"] = str(path.relative_to(self.out))
        draw = ("figures" in self.wanted or self.video is not None) and k % self.settings.figure_every == 0
        if draw:
            from ..viz import save_png

            p = self.pipeline
            events = p.view.events("left", frame.t_us - p.window_us, frame.t_us)
            image = figure(events, frame, method=p.method.name, max_disp=p.method.max_disp,
                           max_depth_m=self.settings.max_depth_m)
            if "figures" in self.wanted:
                path = self.out / "figures" / f"{k:06d}.png"
                save_png(path, image)
                files["figure"] = str(path.relative_to(self.out))
            if self.video is not None:
                self.video.write(image)
        self._times.write(f"{frame.t_us}\n")
        record = {"index": k, "t_us": frame.t_us, "latency_ms": round(frame.latency_ms, 3),
                  "compute_ms": round(frame.compute_ms, 3), "density": round(frame.density, 6),
                  "history_us": frame.history_us, "short_history": frame.short_history, "files": files}
        self.records.append(record)
        return record

    def finish(self, summary: dict) -> Path:
        """Close the video and timestamps, write ``run.json``; returns its path."""
        from .. import cpu_info

        if self.video is not None:
            self.video.close()
        self._times.close()
        p = self.pipeline
        data = {**p.describe(), "settings": self.settings.as_dict(), "versions": versions(),
                "cpu": {"model": cpu_info().model, "describe": cpu_info().describe(), **cpu_info().as_dict()},
                "outputs_written": sorted(self.wanted),
                "video": None if self.video is None or self.video.path is None else self.video.path.name,
                "summary": summary,
                "short_history_outputs": [r["index"] for r in self.records if r["short_history"]],
                "outputs": self.records}
        path = self.out / "run.json"
        _write_json(path, data)
        return path

    def abort(self) -> None:
        if self.video is not None:
            self.video.close()
        if not self._times.closed:
            self._times.close()
