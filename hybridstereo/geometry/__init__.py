"""Stereo geometry: calibration, event rectification, disparity ↔ depth (DESIGN §2)."""

from ._calibration import PAPER_RIGS, StereoCalibration, canonical_distortion_model
from ._depth import check_rig, depth_to_disparity, disparity_to_depth
from ._errors import CalibrationError
from ._kernels import remap_events_reference
from ._rectify import (
    EventRectifier,
    StereoRectifier,
    forward_rectify_map,
    read_rectify_map_h5,
    write_rectify_map_h5,
)

__all__ = [
    "CalibrationError",
    "EventRectifier",
    "PAPER_RIGS",
    "StereoCalibration",
    "StereoRectifier",
    "canonical_distortion_model",
    "check_rig",
    "depth_to_disparity",
    "disparity_to_depth",
    "forward_rectify_map",
    "read_rectify_map_h5",
    "remap_events_reference",
    "write_rectify_map_h5",
]
