"""Depth from a stereo event recording or live stream: ``hybridstereo run`` and its library API.

:func:`run` (also ``hybridstereo.run``) reads a recording (anything :func:`hybridstereo.io.open`
reads) or two live cameras (:func:`open_live`, dv-processing's network stream), rectifies the
events with a calibration (:func:`read_calibration`: DSEC, Kalibr, dv-processing), computes
disparity with any method of :data:`hybridstereo.evaluation.METHOD_NAMES` at the times asked
for, and writes KITTI disparity PNGs, depth (``.npy`` m, PNG mm), confidence, figures with colour
bars, a video, ``timestamps.txt`` and ``run.json`` (:class:`OutputWriter`). :class:`DepthPipeline`
is the same without files: ``process(t_us)`` or iteration gives :class:`DepthFrame` objects.
"""

from ._calibration import CALIBRATION_FORMATS, calibration_camera_names, calibration_format, read_calibration
from ._errors import LiveSourceError, RunError
from ._live import DEFAULT_SPAN_US, LiveRecording, open_live, parse_url
from ._methods import AUTO_METHODS, DEFAULT_WINDOW_US, PATTERN_NEEDED_US, RunMethod, build_method, training_window_us
from ._outputs import LEGEND, MAX_PNG_DEPTH_M, OutputWriter, depth_to_png_array, figure
from ._pipeline import DepthFrame, DepthPipeline, RectifiedView, pick_cameras
from ._run import format_summary, run, speed_summary
from ._settings import DEFAULT_RATE_HZ, OUTPUTS, RECTIFY_MODES, RunSettings

__all__ = [
    "AUTO_METHODS", "CALIBRATION_FORMATS", "DEFAULT_RATE_HZ", "DEFAULT_SPAN_US", "DEFAULT_WINDOW_US", "LEGEND",
    "MAX_PNG_DEPTH_M", "OUTPUTS", "PATTERN_NEEDED_US", "RECTIFY_MODES", "DepthFrame", "DepthPipeline",
    "LiveRecording", "LiveSourceError", "OutputWriter", "RectifiedView", "RunError", "RunMethod", "RunSettings",
    "build_method", "calibration_camera_names", "calibration_format", "depth_to_png_array", "figure",
    "format_summary", "open_live", "parse_url", "pick_cameras", "read_calibration", "run", "speed_summary",
    "training_window_us",
]
