"""Atomic outputs: one rule for existing targets, no-clobber publishing, stale temporaries of dead writers only."""

import os
import subprocess
import sys
import threading

import pytest

from hybridstereo._atomic import PendingOutput, atomic_output, partial_path, remove_stale_partials


def test_of_two_writers_racing_for_a_new_target_exactly_one_wins(tmp_path):
    target = tmp_path / "out.txt"
    outcomes = []
    barrier = threading.Barrier(2)

    def writer(text):
        try:
            with atomic_output(target, error=FileExistsError) as tmp:
                tmp.write_text(text)
                barrier.wait()  # both hold a complete temporary before either publishes
            outcomes.append(text)
        except FileExistsError as exc:
            outcomes.append(str(exc))

    threads = [threading.Thread(target=writer, args=(t,)) for t in ("first", "second")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    winners = [o for o in outcomes if o in ("first", "second")]
    assert len(winners) == 1 and target.read_text() == winners[0]
    assert [o for o in outcomes if o not in winners][0].endswith("appeared while writing; not replaced "
                                                                 "(pass overwrite=True to replace it)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_existing_target_needs_overwrite_and_is_replaced_whole(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(FileExistsError, match="already exists; pass overwrite=True"):
        PendingOutput(target, error=FileExistsError)
    with pytest.raises(ZeroDivisionError):
        with atomic_output(target, overwrite=True) as tmp:
            tmp.write_text("half")
            1 / 0
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    folder = tmp_path / "seq"
    folder.mkdir()
    (folder / "a").write_text("old")
    with atomic_output(folder, overwrite=True) as tmp:
        tmp.mkdir()
        (tmp / "b").write_text("new")
    assert sorted(p.name for p in folder.iterdir()) == ["b"]


def test_only_temporaries_of_dead_writers_are_removed(tmp_path):
    target = tmp_path / "out.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = target.with_name(f".out.h5.partial-{int(dead.stdout)}-0000abcd")
    stale.mkdir()
    live = partial_path(target)  # this process: still writing
    live.write_text("x")
    other = tmp_path / ".other.h5.partial-1-00000000"
    other.write_text("x")
    assert remove_stale_partials(target) == [stale]
    assert live.exists() and other.exists() and not stale.exists()
    assert str(os.getpid()) in live.name


def test_missing_folder_is_the_given_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        PendingOutput(tmp_path / "none" / "out.txt", error=ValueError)


FULL_DISK = r'''
import resource, signal, sys
import numpy as np
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
kind, path = sys.argv[1], sys.argv[2]
if kind == "weights":
    from hybridstereo.learned import ActiveEventNet, save_weights
    net = ActiveEventNet(max_disp=48)
resource.setrlimit(resource.RLIMIT_FSIZE, (50_000, 50_000))  # files cannot grow beyond: EFBIG, like a full disk
try:
    if kind == "rectify_map":
        from hybridstereo.geometry import write_rectify_map_h5
        write_rectify_map_h5(path, np.zeros((260, 346, 2), np.float32))
    elif kind == "calibration":
        from hybridstereo.geometry import StereoCalibration
        calib = StereoCalibration.ideal(346, 260, focal_px=340.0, baseline_m=0.06)
        open(path, "w").write("old\n")
        resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100))
        calib.to_yaml(path)
    else:
        save_weights(net, path)
except OSError as exc:
    print("OSError:", exc)
'''


@pytest.mark.parametrize("kind", ["rectify_map", "calibration", "weights"])
def test_other_writers_survive_a_full_disk(tmp_path, kind):
    script = tmp_path / "full.py"
    script.write_text(FULL_DISK)
    folder = tmp_path / "out"
    folder.mkdir()
    target = folder / "file"
    out = subprocess.run([sys.executable, str(script), kind, str(target)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]  # no SIGSEGV from HDF5
    assert "OSError:" in out.stdout and ("no space left" in out.stdout or "File too large" in out.stdout)
    assert [p.name for p in folder.iterdir()] == ([target.name] if kind == "calibration" else [])
    if kind == "calibration":
        assert target.read_text() == "old\n"  # the previous file is kept whole


def test_folder_swap_killed_half_way_is_undone_by_the_next_writer(tmp_path):
    target = tmp_path / "seq"
    target.mkdir()
    (target / "a").write_text("old")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    target.rename(tmp_path / f".seq.replaced-{int(dead.stdout)}-0000abcd")  # the old folder, set aside
    remove_stale_partials(target)
    assert (target / "a").read_text() == "old"
    with atomic_output(target, overwrite=True) as tmp:  # the swap itself (renameat2 exchange where available)
        tmp.mkdir()
        (tmp / "b").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["b"] and sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_new_folder_never_replaces_one_that_appeared(tmp_path):
    target = tmp_path / "seq"
    with pytest.raises(FileExistsError, match="appeared while writing"):
        with atomic_output(target, error=FileExistsError) as tmp:
            tmp.mkdir()
            target.mkdir()  # another writer was faster (an empty folder: a plain rename would replace it)
    assert list(target.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_png_figures_are_replaced_whole(tmp_path):
    import numpy as np

    from hybridstereo.viz import save_png

    path = save_png(tmp_path / "f.png", np.zeros((4, 5, 3), np.uint8))
    save_png(path, np.full((6, 7), 255, np.uint8))
    with pytest.raises(OSError, match="could not write PNG"):
        save_png(tmp_path / "g.unknown", np.zeros((4, 5), np.uint8))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]
