"""Small rigs keep the simulator tests fast (same field of view as the DAVIS346 default)."""

import pytest

from hybridstereo.sim import RigSettings


@pytest.fixture(scope="session")
def small_rig():
    """80 × 60 px with the DAVIS346 field of view (f scaled from 340.6 px at 346 px wide)."""
    return RigSettings(width=80, height=60, focal_px=340.608 * 80 / 346)
