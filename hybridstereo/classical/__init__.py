"""Classical track: OpenCV SGM, a Numba census SGM matcher, reconstruction, projector demodulation."""

from ._census import CensusMatcher, CensusSettings, census_sgm, census_transform, hamming_cost_volume
from ._inputs import ClassicalError

__all__ = ["CensusMatcher", "CensusSettings", "ClassicalError", "census_sgm", "census_transform",
           "hamming_cost_volume"]
