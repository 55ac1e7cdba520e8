"""The IR dot projector: pattern, intrinsics and modulation (square edges are exact times)."""

from ._projector import DotPattern, make_dot_pattern, modulation, shadow_map_intrinsics, square_edges
from ._settings import ProjectorSettings

__all__ = ["DotPattern", "ProjectorSettings", "make_dot_pattern", "modulation", "shadow_map_intrinsics",
           "square_edges"]
