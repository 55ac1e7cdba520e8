"""Ray-cast rendering of the rig's two views (irradiance, depth) and ground-truth disparity."""

from ._render import RaycastSource, ViewSample, disparity_from_depths
from ._stereo_pair import StereoPairSource, motorcycle_settings, stereo_pair_source

__all__ = ["RaycastSource", "StereoPairSource", "ViewSample", "disparity_from_depths", "motorcycle_settings",
           "stereo_pair_source"]
