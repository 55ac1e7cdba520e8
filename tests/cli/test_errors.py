"""Issue 14 command line: bad invocations end with one line on stderr and exit code 2 (usage) or 1 (runtime)."""

import pytest

from hybridstereo import __version__
from hybridstereo.cli import main
from hybridstereo.io import RecordingError
from hybridstereo.io.dataset import SequenceWriter
from hybridstereo.io.text import write_npz
from hybridstereo.synthetic import blinking_dot_pair, slanted_plane_disparity


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    disp = slanted_plane_disparity(40, 60, d0=5.0, dx=0.05, dy=0.0)
    left, right, _ = blinking_dot_pair(disp, duration_us=100_000, rng=0)
    with SequenceWriter(root / "data" / "test" / "seq", width=60, height=40) as w:
        w.append_events("left", left)
        w.append_events("right", right)
        w.add_disparity(50_000, disp)
        w.add_disparity(100_000, disp)
    write_npz(root / "rec.npz", {"events": left})
    (root / "binary.yaml").write_bytes(b"\x00\x01\xff\xfe")
    (root / "junk.h5").write_bytes(b"not hdf5 at all")
    return root


def _run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


USAGE = [  # argparse rejects these before any work: usage line + one error line
    ["simulate", "--preset", "static", "--duration", "-1", "--out", "{o}"],
    ["simulate", "--preset", "static", "--duration", "nan", "--out", "{o}"],
    ["simulate", "--preset", "static", "--f-mod", "0", "--out", "{o}"],
    ["simulate-dataset", "--out", "{o}", "--workers", "0"],
    ["simulate-dataset", "--out", "{o}", "--duration", "0"],
    ["demo", "--duration", "inf"],
    ["eval", "--data", "{d}", "--out", "{o}", "--methods", ","],
    ["eval", "--data", "{d}", "--out", "{o}", "--methods", "sgbm,,census"],
    ["eval", "--data", "{d}", "--out", "{o}", "--methods", "psm"],
    ["eval", "--data", "{d}", "--out", "{o}", "--weights", "nonsense"],
    ["eval", "--data", "{d}", "--out", "{o}", "--device", "gpu"],
    ["eval", "--data", "{d}", "--out", "{o}", "--max-labels", "0"],
    ["train", "--out", "{o}", "--crop-schedule", "big"],
    ["train", "--out", "{o}", "--lr-milestones", "a,b"],
    ["train", "--out", "{o}", "--threads", "-1"],
    ["train", "--out", "{o}", "--device", "gpu"],
    ["convert", "{r}", "{o}.h5", "--window-ms", "0"],
]


@pytest.mark.parametrize("argv", USAGE, ids=[" ".join(a[:1] + a[-2:]) for a in USAGE])
def test_bad_arguments_are_usage_errors(files, tmp_path, capsys, argv):
    argv = [a.format(o=tmp_path / "out", d=files / "data", r=files / "rec.npz") for a in argv]
    code, err = _run(argv, capsys)
    assert code == 2 and err.strip().splitlines()[-1].startswith(f"hybridstereo {argv[0]}: error: argument")


FAILING = [  # the library refuses: one line "hybridstereo <command>: <message>"
    (["eval", "--data", "{m}", "--out", "{o}"], 2, "no such dataset folder"),
    (["eval", "--data", "{d}", "--out", "{o}", "--methods", "activeeventnet", "--weights",
      "activeeventnet={m}.safetensors"], 2, "does not exist"),
    (["eval", "--data", "{d}", "--out", "{o}", "--methods", "sgbm", "--weights", "census={m}"], 2,
     "--weights names census, which --methods does not run"),
    (["eval", "--data", "{d}", "--out", "{o}", "--methods", "sgbm", "--max-disp", "64"], 2, "lower max_disp"),
    (["calib", "{b}", "--out", "{o}"], 2, "not a YAML calibration file"),
    (["calib", "{b}", "--out", "{o}", "--format", "dv"], 2, "cannot read calibration file"),
    (["calib", "{m}.yaml", "--out", "{o}"], 1, "No such file or directory"),
    (["convert", "{j}", "{o}.h5", "--quiet"], 2, "the file is mislabelled"),
    (["convert", "{r}", "{r}", "--quiet"], 2, "already exists; pass overwrite=True (--overwrite)"),
    (["convert", "{r}", "{m}/sub/out.h5", "--quiet"], 1, "does not exist"),
    (["simulate", "--preset", "static", "--duration", "0.05", "--out", "{d}", "--name", "test"], 2, "already exists"),
]


@pytest.mark.parametrize("argv, code, message", FAILING, ids=[" ".join(a[:1] + a[-2:]) for a, _, _ in FAILING])
def test_library_errors_are_one_line(files, tmp_path, capsys, argv, code, message):
    argv = [a.format(o=tmp_path / "out", d=files / "data", r=files / "rec.npz", m=tmp_path / "missing",
                     b=files / "binary.yaml", j=files / "junk.h5") for a in argv]
    got, err = _run(argv, capsys)
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and "|" not in ln]  # not tqdm bars
    assert got == code and len(lines) == 1, err
    assert lines[0].startswith(f"hybridstereo {argv[0]}: ") and message in lines[0]


def test_debug_shows_the_traceback(files, tmp_path):
    with pytest.raises(RecordingError, match="already exists"):
        main(["--debug", "convert", str(files / "rec.npz"), str(files / "rec.npz"), "--quiet"])
    with pytest.raises(RecordingError, match="already exists"):
        main(["convert", str(files / "rec.npz"), str(files / "rec.npz"), "--quiet", "--debug"])


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"hybridstereo {__version__}"


def test_convert_overwrite_flag(files, tmp_path, capsys):
    out = tmp_path / "copy.npz"
    assert main(["convert", str(files / "rec.npz"), str(out), "--quiet"]) == 0
    assert main(["convert", str(files / "rec.npz"), str(out), "--quiet"]) == 2
    assert main(["convert", str(files / "rec.npz"), str(out), "--quiet", "--overwrite"]) == 0


def test_full_disk_is_exit_1_with_one_line(files, tmp_path):
    import subprocess
    import sys

    code = ("import resource, signal, sys\n"
            "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
            "resource.setrlimit(resource.RLIMIT_FSIZE, (4000, 4000))\n"
            "from hybridstereo.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for target in ("o.h5", "o.txt", "seq"):
        result = subprocess.run([sys.executable, "-c", code, "convert", str(files / "rec.npz"), str(out_dir / target),
                                 "--quiet", "--no-compression"] + (["--left", "events"] if target == "seq" else []),
                                capture_output=True, text=True, timeout=120)
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 1 and len(lines) == 1, result.stderr[-2000:]
        assert lines[0].startswith("hybridstereo convert: ") and "no space left" in lines[0]
        assert list(out_dir.iterdir()) == []
