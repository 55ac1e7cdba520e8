"""Bounded fuzz corpus: truncated, corrupted and mislabelled files raise only RecordingError.

Each example starts from a small valid file of one format, truncates it, overwrites
a few bytes and/or renames it to another extension, then opens it and reads every
camera, frame and trigger. Success is allowed (a byte flip inside a coordinate can
leave a valid file); any exception other than RecordingError fails the test.
"""

import functools
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridstereo import EventStream
from hybridstereo.io import RecordingError, SensorSizeWarning, open
from hybridstereo.io.aedat4 import TRIGGER_DTYPE, write_aedat4
from hybridstereo.io.h5 import write_h5
from hybridstereo.io.rosbag import write_bag
from hybridstereo.io.text import write_npz, write_text

FORMATS = ("h5", "h5raw", "aedat4", "bag", "npz", "npy", "txt")
EXTENSIONS = (".h5", ".aedat4", ".bag", ".npz", ".npy", ".txt", ".csv", ".dat", "")


@functools.lru_cache(maxsize=1)
def corpus() -> dict:
    """Valid seed files of every format, as bytes (built once per session)."""
    with tempfile.TemporaryDirectory() as tmp:
        return _build(Path(tmp))


def _build(root: Path) -> dict:
    rng = np.random.default_rng(5)
    n = 3000
    s = EventStream.from_arrays(x=rng.integers(0, 346, n), y=rng.integers(0, 260, n),
                                t=np.sort(rng.integers(0, 100_000, n)), p=rng.integers(0, 2, n), width=346, height=260)
    files = {
        "h5": root / "e.h5", "h5raw": root / "raw.h5", "aedat4": root / "e.aedat4", "bag": root / "e.bag",
        "npz": root / "e.npz", "npy": root / "e.npy", "txt": root / "e.txt",
    }
    write_h5(files["h5"], s, chunk_events=512)
    write_h5(files["h5raw"], s, compression=None, chunk_events=512)
    write_aedat4(files["aedat4"], {"L": s, "R": s[:1000]}, triggers={"L": np.zeros(2, TRIGGER_DTYPE)},
                 t_offset_us=10**15)
    write_bag(files["bag"], {"/dvs/left/events": s}, events_per_message=400)
    write_npz(files["npz"], {"left": s})
    arr = np.zeros(n, dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "u1")])
    arr["x"], arr["y"], arr["t"], arr["p"] = s.x, s.y, s.t, s.p
    np.save(files["npy"], arr)
    write_text(files["txt"], s[:500])
    return {k: p.read_bytes() for k, p in files.items()}


def read_everything(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SensorSizeWarning)
        with open(path) as rec:
            for c in rec.cameras:
                rec.events(c)
                rec.events(c, 1000, 50_000)
                rec.frames(c)
                rec.triggers(c)


@settings(max_examples=400, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(fmt=st.sampled_from(FORMATS), cut=st.floats(0.0, 1.0), n_flips=st.integers(0, 6),
       flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), min_size=6, max_size=6),
       ext=st.sampled_from(EXTENSIONS + ("same",) * 6), truncate=st.booleans())
def test_damaged_files_raise_only_recording_errors(tmp_path_factory, fmt, cut, n_flips, flips, ext, truncate):
    data = bytearray(corpus()[fmt])
    if truncate:
        data = data[: int(cut * len(data))]
    for pos, value in flips[:n_flips]:
        if data:
            data[min(int(pos * len(data)), len(data) - 1)] = value
    folder = tmp_path_factory.mktemp("case")
    suffix = {"h5raw": ".h5", "txt": ".txt"}.get(fmt, f".{fmt}") if ext == "same" else ext
    path = folder / f"rec{suffix}"
    path.write_bytes(bytes(data))
    try:
        read_everything(path)
    except RecordingError as exc:
        assert str(path) in str(exc) or str(folder) in str(exc)
    finally:
        shutil.rmtree(folder)
