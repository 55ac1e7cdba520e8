"""The ``hybridstereo`` command line: one sub-command a module (``_<name>.py`` with ``register``)."""

from __future__ import annotations

import argparse
import importlib
import sys

# sub-command modules in help order; each defines register(subparsers) -> parser with func=run(args)
_COMMANDS = ("demo", "calib", "convert", "simulate", "simulate-dataset", "eval", "train")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hybridstereo", description="Active event-based stereo toolkit.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module(f"hybridstereo.cli._{name.replace('-', '_')}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
