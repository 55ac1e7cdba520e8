"""The interface every image-pair matcher object shares (OpenCV's ``StereoMatcher`` habit)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ._inputs import ClassicalError, pair_as_uint8


class StereoMatcher(ABC):
    """An image-pair matcher: settings at construction, then ``compute(left, right)`` per pair.

    ``Matcher.create(**settings)`` builds one from keyword settings (as ``cv2.StereoSGBM.create``);
    ``Matcher(settings)`` from a settings object. :meth:`compute` takes one rectified pair of
    single-channel images, ``[H, W]`` or ``[1, H, W]``, uint8 as is and other numeric dtypes mapped
    per image by :func:`hybridstereo.representations.normalize_to_uint8`, and returns float32
    disparity ``[H, W]`` in px with NaN where there is no answer (inside hybridstereo a matcher
    never returns OpenCV's ×16 fixed point). Batches and event streams go through the function
    forms (:func:`hybridstereo.sgm`, :func:`hybridstereo.census_sgm`).
    """

    #: The frozen settings dataclass of this matcher.
    settings_type: type

    def __init__(self, settings=None):
        if settings is None:
            settings = self.settings_type()
        if not isinstance(settings, self.settings_type):
            raise ClassicalError(f"settings: expected {self.settings_type.__name__}, found {type(settings).__name__}")
        self.settings = settings

    @classmethod
    def create(cls, **settings) -> "StereoMatcher":
        """A matcher from keyword settings (every one has a default)."""
        return cls(cls.settings_type(**settings))

    def compute(self, left, right, *, return_confidence: bool = False):
        """Disparity of one rectified pair.

        Parameters
        ----------
        left, right : ndarray, shape (H, W) or (1, H, W)
        return_confidence : bool
            Also return the matcher's confidence in [0, 1] (0 where NaN).

        Returns
        -------
        disparity : ndarray, shape (H, W), float32
            Left-view disparity in px (right pixel ``x - d`` sees left pixel ``x``), NaN invalid.
        confidence : ndarray, shape (H, W), float32
            Only with ``return_confidence``.
        """
        if not isinstance(return_confidence, (bool, np.bool_)):
            raise ClassicalError(f"return_confidence: expected a bool, found {return_confidence!r}")
        left8, right8 = pair_as_uint8(left, right)
        disp, conf = self._compute(left8, right8, bool(return_confidence))
        return (disp, conf) if return_confidence else disp

    @abstractmethod
    def _compute(self, left8: np.ndarray, right8: np.ndarray, with_confidence: bool):
        """(disparity, confidence or None) of one C-contiguous uint8 ``[H, W]`` pair."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.settings!r})"
