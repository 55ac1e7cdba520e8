"""The ``hybridstereo`` command line: one sub-command a module (``_<name>.py`` with ``register``).

Failures end with one line on stderr, never a traceback (``--debug`` shows it): exit code 2
for a usage problem (bad arguments or settings, unreadable inputs, an existing output without
``--overwrite``), 1 for a failure of the system (a full disk, a missing or read-only folder).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# sub-command modules in help order; each defines register(subparsers) -> parser with func=run(args)
_COMMANDS = ("demo", "run", "calib", "convert", "simulate", "simulate-dataset", "eval", "train")
EXIT_RUNTIME, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = argparse.ArgumentParser(prog="hybridstereo", description="Active event-based stereo toolkit.")
    parser.add_argument("--version", action="version", version=f"hybridstereo {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback of a failure")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in _COMMANDS:
        p = importlib.import_module(f"hybridstereo.cli._{name.replace('-', '_')}").register(sub)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the full traceback of a failure")
    return parser


def exit_code(exc: BaseException) -> int | None:
    """Exit code for an exception the command line reports in one line; None for a bug (traceback)."""
    from .._cpu import UnsupportedPrecisionError
    from .._errors import EventFormatError, ShapeError
    from ..classical import ClassicalError
    from ..io import StorageError
    from ..pipeline import RunError
    from ..sim import SimulationError

    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, StorageError):
        return EXIT_RUNTIME
    usage = (EventFormatError, ShapeError, ClassicalError, SimulationError, UnsupportedPrecisionError, RunError)
    if "hybridstereo.learned" in sys.modules:  # its errors can only come from there (importing it loads torch)
        from ..learned import MissingFramesError, MissingWeightsError, ModelSettingsError, WeightsError

        usage += (ModelSettingsError, WeightsError, MissingWeightsError, MissingFramesError)
    if isinstance(exc, usage):
        return EXIT_USAGE
    if isinstance(exc, OSError):
        return EXIT_RUNTIME
    return None


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BaseException as exc:
        code = exit_code(exc)
        if code is None or args.debug:
            raise
        text = "interrupted" if code == EXIT_INTERRUPTED else " ".join(str(exc).split()) or type(exc).__name__
        print(f"hybridstereo {args.command}: {text}", file=sys.stderr)
        return code


if __name__ == "__main__":
    sys.exit(main())
