"""Classical track: OpenCV SGM, a Numba census SGM matcher, reconstruction, projector demodulation.

Public functions take single-channel bins in the package's layout rule — ``[H, W]`` or
``[1, H, W]`` for one image, ``[N, 1, H, W]`` for a batch (the axis before H, W is always
channels, so a 2-channel count image or an ``[H, W, 3]`` picture raises ``ShapeError``) — or
event streams with ``times_us``/``window_us`` (a scalar time gives one ``[H, W]`` answer), and
return float32 disparity in px, ``[H, W]`` or ``[N, H, W]``, with NaN where there is no answer;
``return_confidence=True`` adds a confidence map in [0, 1]. Each image-pair matcher also has an
OpenCV-style object (:class:`StereoMatcher`: ``SGBMMatcher.create(max_disp=64).compute(left, right)``,
:class:`CensusMatcher`); the stream methods (:func:`pattern_sgm`, :func:`sgm_on_reconstruction`)
keep their stream API.

* :func:`sgm` — OpenCV StereoSGBM (modes SGBM, 3WAY, HH, HH4), converted at the adapter
  (:func:`from_opencv_disparity`).
* :func:`census_sgm`, :class:`CensusMatcher` — census transform (5x5, 7x7, 9x7) + Hamming
  costs + 4/8-path SGM + WTA, uniqueness, left-right check, sub-pixel, speckle removal,
  in Numba with reusable buffers (``_kernels.py``; NumPy references in ``_reference.py``).
* :func:`reconstruct`, :class:`IntensityReconstructor` — complementary-filter intensity
  from events (and APS frames); :func:`sgm_on_reconstruction` is the paper's "SGM" baseline.
* :func:`estimate_modulation`, :func:`clock_offset_us`, :func:`choose_sharpness`, :func:`pattern_image`,
  :func:`pattern_evidence`, :func:`pattern_sgm` — projector-aware matching.

Tests: ``.venv/bin/pytest tests/classical -q`` (the 8-path reference checks are
``-m slow``). Speed/accuracy: ``.venv/bin/python benchmarks/classical.py``.
"""

from ._census import CensusMatcher, CensusSettings, census_sgm, census_transform, hamming_cost_volume
from ._inputs import ClassicalError, bins_as_uint8
from ._matcher import StereoMatcher
from ._pattern import (choose_sharpness, clock_offset_us, estimate_modulation, lock_in, pattern_evidence,
                       pattern_image, pattern_sgm)
from ._reconstruct import IntensityReconstructor, ReconstructionSettings, reconstruct, sgm_on_reconstruction
from ._sgm import SGBMMatcher, SGBMSettings, from_opencv_disparity, sgm

__all__ = ["CensusMatcher", "CensusSettings", "ClassicalError", "IntensityReconstructor", "ReconstructionSettings",
           "SGBMMatcher", "SGBMSettings", "StereoMatcher", "bins_as_uint8", "census_sgm", "census_transform", "choose_sharpness", "clock_offset_us",
           "estimate_modulation", "from_opencv_disparity", "hamming_cost_volume", "lock_in", "pattern_evidence",
           "pattern_image", "pattern_sgm", "reconstruct", "sgm", "sgm_on_reconstruction"]
