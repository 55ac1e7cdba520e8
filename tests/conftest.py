"""Shared fixtures: a DAVIS346-sized synthetic stereo pair with known disparity."""

import numpy as np
import pytest

from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


@pytest.fixture(scope="session")
def slanted_pair():
    """(left, right, gt): blinking dots on a slanted plane, d ≈ 12–22 px, 50 ms."""
    return blinking_dot_pair(slanted_plane_disparity(), duration_us=50_000, rng=1234)


@pytest.fixture
def rng():
    return np.random.default_rng(0)
