"""Disparity and depth metrics: EPE, RMSE, D1-all, >N px, density, AbsRel (DESIGN §7)."""

from ._disparity import DEFAULT_DEPTH_RANGES_M, METRIC_KEYS, evaluate, evaluate_depth
from ._fill import fill_background, fill_guided, fill_nearest, oracle_constant

__all__ = ["DEFAULT_DEPTH_RANGES_M", "METRIC_KEYS", "evaluate", "evaluate_depth", "fill_background", "fill_guided",
           "fill_nearest", "oracle_constant"]
