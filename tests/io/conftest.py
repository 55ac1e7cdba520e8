"""Fixtures of the io tests: random time-sorted streams with all four fields exercised."""

import numpy as np
import pytest

from hybridstereo import EventStream


def random_stream(n, *, width=346, height=260, t0=0, duration_us=200_000, seed=0):
    """``n`` random events with repeated timestamps, both polarities, full sensor range."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(t0, t0 + duration_us, n))
    t[1::7] = t[0::7][: t[1::7].size]  # equal timestamps (stable order must survive)
    t = np.sort(t, kind="stable")
    x = rng.integers(0, width, n)
    y = rng.integers(0, height, n)
    x[:1], y[:1] = width - 1, height - 1
    p = rng.integers(0, 2, n)
    return EventStream.from_arrays(x=x, y=y, t=t, p=p, width=width, height=height)


@pytest.fixture
def stream():
    return random_stream(20_000)


@pytest.fixture
def stereo():
    return random_stream(15_000, seed=1), random_stream(12_000, seed=2, t0=137)


@pytest.fixture
def make_stream():
    """The :func:`random_stream` factory."""
    return random_stream
