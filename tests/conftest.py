"""Shared fixtures: a DAVIS346-sized synthetic stereo pair with known disparity."""

import os

import numpy as np
import pytest

from hybridstereo import cpu_info
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity

# predict's default runtime, "auto", exports and times every new network on its first call (seconds each):
# the suite runs torch unless told otherwise; tests/learned/test_runtime.py covers "auto" and ONNX Runtime.
os.environ.setdefault("HYBRIDSTEREO_RUNTIME", "torch")

#: Marks a test that runs bf16 convolutions: skipped (with the reason) only where the CPU cannot,
#: or where HYBRIDSTEREO_NO_BF16=1 asks to exercise the no-bf16 path.
requires_bf16 = pytest.mark.skipif(not cpu_info().bf16_convolutions,
                                   reason=f"no bf16 convolutions: {cpu_info().missing_bf16_features()}")


#: Child-process code printing its own peak memory in KiB: VmHWM is per address space, so unlike
#: ru_maxrss it does not inherit the high-water mark of the (large) pytest process that spawned it.
PEAK_KIB = ("def _peak():\n"
            "    try:\n"
            "        return next(int(l.split()[1]) for l in open('/proc/self/status') if l.startswith('VmHWM:'))\n"
            "    except (OSError, StopIteration):\n"
            "        import resource\n"
            "        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "print(_peak())\n")


@pytest.fixture(scope="session")
def slanted_pair():
    """(left, right, gt): blinking dots on a slanted plane, d ≈ 12–22 px, 50 ms."""
    return blinking_dot_pair(slanted_plane_disparity(), duration_us=50_000, rng=1234)


@pytest.fixture
def rng():
    return np.random.default_rng(0)
