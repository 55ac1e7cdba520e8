"""A one-hour recording is streamed: peak memory does not grow with the length of the input."""

import subprocess
import sys

import numpy as np
import pytest

from hybridstereo import EventStream

from ..conftest import PEAK_KIB

RATE_EV_S = 500  # per camera
W, H = 64, 48


def _write(path, duration_s, rng):
    from hybridstereo.io.aedat4 import Aedat4Writer

    with Aedat4Writer(path, {"DAVIS346_LEFT": (W, H), "DAVIS346_RIGHT": (W, H)}, overwrite=True) as w:
        for a in range(0, duration_s, 60):  # a minute at a time: the writer is streamed too
            for cam in ("DAVIS346_LEFT", "DAVIS346_RIGHT"):
                n = RATE_EV_S * 60
                t = np.sort(rng.integers(a * 1_000_000, (a + 60) * 1_000_000, n))
                w.append_events(cam, EventStream.from_arrays(x=rng.integers(0, W, n), y=rng.integers(0, H, n), t=t,
                                                             p=rng.integers(0, 2, n), width=W, height=H))


def _peak_kib(path, rate_hz):
    code = ("import hybridstereo as hs\n"
            f"r = hs.run({str(path)!r}, None, method='sgbm', rate_hz={rate_hz}, max_disp=16, echo=None)\n"
            "print(r['outputs'])\n" + PEAK_KIB)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}).stdout.split()
    return int(out[0]), int(out[1])


@pytest.mark.parametrize("hours", [1])
def test_peak_memory_is_bounded_on_an_hour_long_recording(tmp_path, hours):
    rng = np.random.default_rng(0)
    short, long = tmp_path / "short.aedat4", tmp_path / "long.aedat4"
    _write(short, 60, rng)
    _write(long, 3600 * hours, rng)
    n_short, peak_short = _peak_kib(short, 1.0)
    n_long, peak_long = _peak_kib(long, 1 / 60)  # about as many outputs, spread over the hour
    assert n_long >= 59 and n_short >= 59
    event_kib = 2 * RATE_EV_S * 3600 * hours * 16 // 1024  # the long file's events in memory: 56 MiB
    print(f"peak {peak_short} KiB (1 min) vs {peak_long} KiB (1 h); events of the hour {event_kib} KiB")
    assert peak_long - peak_short < event_kib / 4, (peak_short, peak_long)
