"""Bounded fuzz corpus: truncated, corrupted and mislabelled files raise only RecordingError.

Two layers: a hypothesis corpus in this process, and per reader seeded cases each in its own forked
process (native crashes and peak memory < 1 GB are checked there).

Each example starts from a small valid file of one format, truncates it, overwrites
a few bytes and/or renames it to another extension, then opens it and reads every
camera, frame and trigger. Success is allowed (a byte flip inside a coordinate can
leave a valid file); any exception other than RecordingError fails the test.
"""

import functools
import json
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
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


# ------------------------------------------------------------------ native crashes and memory, per reader
# The hypothesis test above runs in this process: a segfault in a native library (HDF5, faery, zlib) or an
# allocation of what a damaged header claims would take the whole test run down. Here every case runs in
# its own forked process (a small fork server per reader, so imports happen once); the server reports each
# case's exit status and peak memory.
FORK_SERVER = r'''
import json, os, resource, shutil, sys, warnings
from pathlib import Path
import numpy as np
from hybridstereo.io import RecordingError, SensorSizeWarning, open as open_recording

seed_path, suffix, cases, rng_seed, folder = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
seed = Path(seed_path)
members = sorted(p.relative_to(seed) for p in seed.rglob("*") if p.is_file()) if seed.is_dir() else None
rng = np.random.default_rng(rng_seed)


def mutate(data):
    data = bytearray(data)
    if rng.random() < 0.4:
        data = data[: int(rng.integers(0, len(data)))]
    for _ in range(int(rng.integers(1, 7))):
        if not data:
            break
        i = int(rng.integers(0, len(data)))
        if rng.random() < 0.3 and i + 8 <= len(data):  # a size or offset field made huge
            huge = (2**31, 2**32 - 1, 2**40, 2**62, 2**64 - 1)[int(rng.integers(0, 5))]
            data[i:i + 8] = huge.to_bytes(8, "little")
        else:
            data[i] = int(rng.integers(0, 256))
    return bytes(data)


def read_everything(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SensorSizeWarning)
        with open_recording(path) as rec:
            for c in rec.cameras:
                rec.events(c)
                rec.events(c, 1000, 50_000)
                rec.frames(c)
                rec.triggers(c)


for case in range(cases):
    path = Path(folder) / f"case{case}{suffix}"
    if members is None:  # a file: mutate it
        target = path
        data = mutate(seed.read_bytes())
    else:  # a folder (sequence, ROS2 bag): mutate one of its files
        shutil.copytree(seed, path)
        target = path / members[int(rng.integers(0, len(members)))]
        data = mutate(target.read_bytes())
    target.write_bytes(data)
    pid = os.fork()
    if pid == 0:
        resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))  # a runaway allocation fails, not the machine
        code = 0
        try:
            read_everything(path)
        except RecordingError:
            code = 1
        except BaseException as exc:
            print(json.dumps({"case": case, "error": f"{type(exc).__name__}: {exc}"[:400]}), flush=True)
            code = 3
        os._exit(code)  # no interpreter teardown in the fork
    _, status, usage = os.wait4(pid, 0)
    print(json.dumps({"case": case, "exit": os.waitstatus_to_exitcode(status), "maxrss_kib": usage.ru_maxrss,
                      "file": str(target)}), flush=True)
    shutil.rmtree(path) if members is not None else path.unlink()
'''
SUFFIX = {"h5": ".h5", "h5raw": ".h5", "aedat4": ".aedat4", "bag": ".bag", "npz": ".npz", "npy": ".npy",
          "txt": ".txt", "sequence": "", "ros2": ""}


def _folder_seed(fmt: str, path: Path) -> Path:
    """A small valid sequence folder or ROS2 bag folder."""
    from hybridstereo.io.dataset import SequenceWriter

    rng = np.random.default_rng(6)
    n = 800
    s = EventStream.from_arrays(x=rng.integers(0, 64, n), y=rng.integers(0, 48, n),
                                t=np.sort(rng.integers(0, 100_000, n)), p=rng.integers(0, 2, n), width=64, height=48)
    if fmt == "ros2":
        write_bag(path, {"/dvs/left/events": s, "/dvs/right/events": s[:300]}, ros="ros2", events_per_message=200)
        return path
    with SequenceWriter(path, width=64, height=48, compression=None) as w:
        w.append_events("left", s)
        w.append_events("right", s[:300])
        w.add_disparity(50_000, np.full((48, 64), 3.5, np.float32))
        w.add_frame("left", 40_000, np.zeros((48, 64), np.uint8))
        w.set_meta({"light": "normal"})
    return path


@pytest.mark.parametrize("fmt", FORMATS + ("sequence", "ros2"))
def test_each_case_in_its_own_process_raises_only_recording_errors(tmp_path, fmt):
    """Seeded mutations of a small valid file (or of one file of a folder); HYBRIDSTEREO_FUZZ_CASES raises the
    number of cases per reader for a deeper local run."""
    seed_file = tmp_path / f"seed{SUFFIX[fmt]}"
    if fmt in ("sequence", "ros2"):
        _folder_seed(fmt, seed_file)
    else:
        seed_file.write_bytes(corpus()[fmt])
    server = tmp_path / "server.py"
    server.write_text(FORK_SERVER)
    cases = int(os.environ.get("HYBRIDSTEREO_FUZZ_CASES", "12"))
    cases_dir = tmp_path / "cases"
    cases_dir.mkdir()
    out = subprocess.run([sys.executable, str(server), str(seed_file), SUFFIX[fmt], str(cases),
                          str(sorted(SUFFIX).index(fmt)), str(cases_dir)],
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-3000:]
    reports = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    errors = [r for r in reports if "error" in r]
    assert errors == []
    finished = [r for r in reports if "exit" in r]
    assert len(finished) == cases
    crashed = [r for r in finished if r["exit"] not in (0, 1)]
    assert crashed == []  # read (0) or RecordingError (1); no signal (SIGSEGV, SIGBUS, SIGKILL), no other exit
    assert any(r["exit"] == 1 for r in finished)  # the mutations do damage the files
    assert max(r["maxrss_kib"] for r in finished) * 1024 < 1 << 30
