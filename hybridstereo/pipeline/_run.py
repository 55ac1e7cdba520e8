"""``hybridstereo.run``: a recording or live stream in, disparity and depth files out."""

from __future__ import annotations

import logging
import statistics
import sys
import time

from ._pipeline import DepthPipeline
from ._settings import RunSettings

log = logging.getLogger("hybridstereo.run")


def _progress(total: int | None, show: bool | None):
    """A tqdm bar on a terminal; otherwise None (log lines are written instead)."""
    if show is None:
        show = sys.stderr.isatty()
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="depth", unit="map")


def speed_summary(records: list[dict], wall_s: float, method: str) -> dict:
    """Outputs per second of wall time and event-to-depth latency (median, 95th percentile, ms)."""
    lat = sorted(r["latency_ms"] for r in records)
    out = {"method": method, "outputs": len(records), "wall_s": round(wall_s, 3),
           "outputs_per_s": round(len(records) / wall_s, 3) if wall_s > 0 and records else 0.0,
           "latency_ms_median": round(statistics.median(lat), 3) if lat else None,
           "latency_ms_p95": round(lat[min(len(lat) - 1, int(0.95 * len(lat)))], 3) if lat else None}
    return out


def format_summary(summary: dict) -> str:
    """One paragraph for the end of a run."""
    text = (f"{summary['method']}: {summary['outputs']} outputs in {summary['wall_s']:.1f} s = "
            f"{summary['outputs_per_s']:.2f} outputs/s")
    if summary.get("latency_ms_median") is not None:
        text += (f"; event-to-depth latency median {summary['latency_ms_median']:.1f} ms, "
                 f"95% {summary['latency_ms_p95']:.1f} ms")
    skipped = summary.get("skipped", {})
    if any(skipped.values()):
        text += "; left out: " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in skipped.items() if v)
    live = summary.get("live")
    if live:
        text += (f"; live: {live['events_received']} events received, {live['events_dropped']} dropped, "
                 f"{live['disconnects']} disconnects, {live['reconnects']} reconnects")
    return text


def run(source, out_dir=None, *, calibration=None, right=None, settings: RunSettings | None = None,
        left_camera: str | None = None, right_camera: str | None = None, overwrite: bool = False,
        progress: bool | None = None, echo=print, t_offset_us: int | None = None, **overrides) -> dict:
    """Disparity (and depth, with a calibration) of a recording or live stream, written to ``out_dir``.

    Parameters
    ----------
    source : path, Recording or LiveRecording, or ``"tcp://HOST:PORT"``
        Anything :func:`hybridstereo.io.open` reads; a live left camera with ``right``.
    out_dir : path, optional
        Where :class:`~hybridstereo.pipeline.OutputWriter` writes; None writes nothing and only
        returns the summary (and the frames, under ``"frames"``, when ``keep_frames``).
    calibration : path or StereoCalibration, optional
    right : str, optional
        ``"tcp://HOST:PORT"`` of the right camera of a live source.
    settings : RunSettings, optional
        Keyword arguments override its fields (``method=``, ``rate_hz=``, ``window_us=`` ...).
    left_camera, right_camera : str, optional
        Camera names or serials in the input.
    progress : bool, optional
        Progress bar (default: when stderr is a terminal; otherwise log lines).
    echo : callable
        Where the final speed line goes (``print``; None for silence).
    t_offset_us : int, optional
        Live sources: absolute µs of t = 0 (default: the earliest first event of the cameras).

    Returns
    -------
    dict
        The summary stored in ``run.json`` (outputs, outputs/s, latency, what was left out, the live
        counts) plus ``run_json`` (its path) and ``pipeline`` facts (method, window, t_offset_us).
    """
    keep = overrides.pop("keep_frames", False)
    if right is not None:
        from ._live import open_live

        pipe_source = open_live(source, right, span_us=None, t_offset_us=t_offset_us)
        owned = True
    else:
        pipe_source, owned = source, False
    pipeline = None
    try:
        pipeline = DepthPipeline(pipe_source, calibration=calibration, settings=settings, left=left_camera,
                                 right=right_camera, **overrides)
        if owned:
            pipeline._owned = True
        return _drive(pipeline, out_dir, overwrite=overwrite, progress=progress, echo=echo, keep=keep)
    finally:
        if pipeline is not None:
            pipeline.close()
        elif owned:
            pipe_source.close()


def _drive(pipeline: DepthPipeline, out_dir, *, overwrite, progress, echo, keep) -> dict:
    from ._outputs import OutputWriter

    writer = None if out_dir is None else OutputWriter(out_dir, pipeline, overwrite=overwrite)
    skipped = {"no_history": 0, "after_end": 0}
    total = None
    if not pipeline.live:
        times, skipped = pipeline.output_times()
        total = len(times)
    m = pipeline.method
    log.info("%s: window %d µs, history used %d µs (needed %d µs), %s outputs", m.name, m.window_us, m.used_us,
             m.needed_us, "live" if total is None else total)
    bar = _progress(total, progress)
    frames, records = [], []
    start = time.perf_counter()
    last_log = start
    try:
        for frame in pipeline:
            record = writer.write(frame) if writer is not None else {
                "index": frame.index, "t_us": frame.t_us, "latency_ms": frame.latency_ms,
                "compute_ms": frame.compute_ms, "density": frame.density, "history_us": frame.history_us,
                "short_history": frame.short_history}
            records.append(record)
            if keep:
                frames.append(frame)
            if bar is not None:
                bar.update(1)
            elif time.perf_counter() - last_log >= 10.0:
                last_log = time.perf_counter()
                log.info("%d%s outputs, t = %.3f s", len(records), "" if total is None else f"/{total}",
                         frame.t_us / 1e6)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    summary = speed_summary(records, wall, m.name)
    live = getattr(pipeline, "live_stats", None)
    if pipeline.live:
        skipped = {"behind": live["outputs_skipped"], "no_history": 0, "after_end": 0}
        summary["live"] = {k: v for k, v in live.items() if k != "outputs_skipped"}
    summary["skipped"] = skipped
    summary["rectification_dropped_events"] = dict(pipeline.view.dropped)
    summary["short_history_outputs"] = sum(1 for r in records if r["short_history"])
    result = dict(summary)
    if writer is not None:
        result["run_json"] = str(writer.finish(summary))
    result["window_us"] = m.window_us
    result["t_offset_us"] = pipeline.t_offset_us
    if keep:
        result["frames"] = frames
    if echo is not None:
        echo(format_summary(summary))
    return result
