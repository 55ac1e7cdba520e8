"""Visualisation: disparity colour maps (fixed range, invalid black), event images, error maps, PNG panels.

Every image is RGB ``uint8 [H, W, 3]``; PNGs are written with OpenCV (no display needed).
"""

from ._colour import (
    KITTI_ERROR_BINS,
    OFF_COLOUR,
    ON_COLOUR,
    OPENCV_COLOUR_MAPS,
    colorbar,
    colorize_disparity,
    colorize_events,
    colour_table,
    error_map,
    make_panel,
    save_panel,
    save_png,
)

__all__ = [
    "KITTI_ERROR_BINS",
    "OFF_COLOUR",
    "ON_COLOUR",
    "OPENCV_COLOUR_MAPS",
    "colorbar",
    "colorize_disparity",
    "colorize_events",
    "colour_table",
    "error_map",
    "make_panel",
    "save_panel",
    "save_png",
]
