"""Issue 14 writers: kill -9, a full disk or a second writer never leaves a partial or corrupt output.

Each kill test runs a child process that rewrites one target over and over (two contents in turn,
``overwrite=True``) and kills it with SIGKILL at a seeded moment: the target must then hold one of
the two contents exactly, and the next write of the target removes the dead writer's temporary.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from hybridstereo import EventStream
from hybridstereo.io import RecordingError, convert, open

WRITERS = ("h5", "npz", "txt", "bag", "aedat4", "sequence")
TARGET = {"h5": "out.h5", "npz": "out.npz", "txt": "out.txt", "bag": "out.bag", "aedat4": "out.aedat4",
          "sequence": "out"}

CHILD = textwrap.dedent('''
    import sys
    import numpy as np
    from hybridstereo import EventStream

    def stream(seed, n):
        rng = np.random.default_rng(seed)
        return EventStream.from_arrays(x=rng.integers(0, 346, n), y=rng.integers(0, 260, n),
                                       t=np.sort(rng.integers(0, 2_000_000, n)), p=rng.integers(0, 2, n),
                                       width=346, height=260)

    def write(kind, path, s, overwrite):
        if kind == "h5":
            from hybridstereo.io.h5 import write_h5
            write_h5(path, s, overwrite=overwrite, chunk_events=4096)
        elif kind == "npz":
            from hybridstereo.io.text import write_npz
            write_npz(path, {"events": s}, overwrite=overwrite)
        elif kind == "txt":
            from hybridstereo.io.text import write_text
            write_text(path, s, overwrite=overwrite)
        elif kind == "bag":
            from hybridstereo.io.rosbag import write_bag
            write_bag(path, {"/events": s}, overwrite=overwrite, events_per_message=2000)
        elif kind == "aedat4":
            from hybridstereo.io.aedat4 import write_aedat4
            write_aedat4(path, {"events": s}, overwrite=overwrite, chunk_events=4096)
        else:
            from hybridstereo.io.dataset import SequenceWriter
            with SequenceWriter(path, width=346, height=260, overwrite=overwrite) as w:
                for a in range(0, len(s), 20_000):
                    w.append_events("left", s[a:a + 20_000])
                    w.append_events("right", s[a:a + 20_000])

    if __name__ == "__main__":
        kind, path, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
        streams = [stream(0, n), stream(1, n + 1)]
        write(kind, path, streams[0], overwrite=True)
        print("ready", flush=True)
        k = 1
        while True:
            write(kind, path, streams[k % 2], overwrite=True)
            k += 1
''')

SIZE = {"txt": 40_000, "aedat4": 100_000}


def _child(tmp_path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    return script


def _stream(seed, n):
    rng = np.random.default_rng(seed)
    return EventStream.from_arrays(x=rng.integers(0, 346, n), y=rng.integers(0, 260, n),
                                   t=np.sort(rng.integers(0, 2_000_000, n)), p=rng.integers(0, 2, n),
                                   width=346, height=260)


def _read(path):
    """The first (or left) camera's events on absolute time (bags store absolute times: the reader moves
    its base onto the first event)."""
    with open(path) as rec:
        return rec.events("left" if "left" in rec.cameras else rec.cameras[0]).shift_time(rec.t_offset_us)


def _partials(folder):
    return sorted(p.name for p in folder.iterdir() if ".partial-" in p.name)


@pytest.mark.parametrize("kind", WRITERS)
def test_kill_9_leaves_the_old_or_the_new_output(tmp_path, kind):
    n = SIZE.get(kind, 200_000)
    folder = tmp_path / "work"
    folder.mkdir()
    target = folder / TARGET[kind]
    with subprocess.Popen([sys.executable, str(_child(tmp_path)), kind, str(target), str(n)],
                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True) as child:
        try:
            assert child.stdout.readline().strip() == "ready"
            time.sleep(np.random.default_rng(WRITERS.index(kind)).uniform(0.05, 0.6))
        finally:
            os.kill(child.pid, signal.SIGKILL)
            child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    back = _read(target)
    assert back.equals(_stream(0, n)) or back.equals(_stream(1, n + 1))
    ns = {"__name__": "child"}
    exec(CHILD, ns)
    ns["write"](kind, target, _stream(2, 500), True)  # the rerun: cleans the dead writer's temporary
    assert _read(target).equals(_stream(2, 500))
    assert _partials(folder) == []


@pytest.mark.parametrize("kind", WRITERS)
def test_existing_output_needs_overwrite_and_failures_leave_nothing(tmp_path, kind):
    ns = {"__name__": "child"}
    exec(CHILD, ns)
    target = tmp_path / TARGET[kind]
    ns["write"](kind, target, _stream(0, 300), False)
    with pytest.raises(RecordingError, match="already exists; pass overwrite=True"):
        ns["write"](kind, target, _stream(1, 300), False)
    assert _read(target).equals(_stream(0, 300))
    ns["write"](kind, target, _stream(1, 300), True)
    assert _read(target).equals(_stream(1, 300))
    assert _partials(tmp_path) == []


FULL_DISK = textwrap.dedent('''
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, 150_000))  # files cannot grow beyond: EFBIG, like ENOSPC
    ns = {"__name__": "child"}
    exec(open(sys.argv[1]).read(), ns)
    from hybridstereo.io import RecordingError
    try:
        ns["write"](sys.argv[2], sys.argv[3], ns["stream"](0, 100_000), False)
    except RecordingError as exc:
        print("RecordingError:", exc)
''')


@pytest.mark.parametrize("kind", WRITERS)
def test_full_disk_is_a_typed_error_and_removes_the_partial_file(tmp_path, kind):
    script = tmp_path / "full.py"
    script.write_text(FULL_DISK)
    folder = tmp_path / "work"
    folder.mkdir()
    out = subprocess.run([sys.executable, str(script), str(_child(tmp_path)), kind, str(folder / TARGET[kind])],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]  # no SIGSEGV / SIGBUS
    assert "RecordingError:" in out.stdout and ("no space left" in out.stdout or "writing failed" in out.stdout)
    assert list(folder.iterdir()) == []


def test_text_keeps_the_time_offset(tmp_path, make_stream):
    s = make_stream(500, t0=-40)
    src = tmp_path / "a.npz"
    from hybridstereo.io.text import write_npz

    write_npz(src, {"events": s}, t_offset_us=1_700_000_000_000_000)
    convert(src, tmp_path / "a.txt")
    with open(tmp_path / "a.txt") as rec:
        assert rec.t_offset_us == 1_700_000_000_000_000
        assert rec.events("events").equals(s)


def test_convert_refuses_an_existing_output_unless_overwrite(tmp_path, make_stream):
    from hybridstereo.io.text import write_npz

    write_npz(tmp_path / "a.npz", {"events": make_stream(300)})
    write_npz(tmp_path / "b.npz", {"events": make_stream(200, seed=3)})
    with pytest.raises(RecordingError, match="already exists"):
        convert(tmp_path / "a.npz", tmp_path / "b.npz")
    assert len(_read(tmp_path / "b.npz")) == 200
    convert(tmp_path / "a.npz", tmp_path / "b.npz", overwrite=True)
    assert len(_read(tmp_path / "b.npz")) == 300


@pytest.mark.parametrize("suffix", [".npz", ".txt", ".aedat4"])
def test_two_converts_racing_for_one_output_exactly_one_wins(tmp_path, suffix):
    from hybridstereo.io.text import write_npz

    sources = []
    for k in range(2):
        sources.append(tmp_path / f"in{k}.npz")
        write_npz(sources[-1], {"events": _stream(k, 60_000 + k)})
    target = tmp_path / f"out{suffix}"
    cmd = [sys.executable, "-m", "hybridstereo", "convert"]
    procs = [subprocess.Popen(cmd + [str(src), str(target), "--quiet"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for src in sources]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    for p in procs:
        p.stderr.close()
    assert sorted(code for code, _ in results) == [0, 2], results
    loser = next(err for code, err in results if code == 2)
    assert "already exists" in loser or "appeared while writing" in loser
    winner = results.index(next(r for r in results if r[0] == 0))
    assert _read(target).equals(_stream(winner, 60_000 + winner))
    assert _partials(tmp_path) == []
