"""Argument types of the command line: bad values end as an argparse usage error (exit 2), not a traceback."""

from __future__ import annotations

import argparse
import math
import re


def positive_int(text: str) -> int:
    """An integer ≥ 1."""
    return _int(text, 1)


def non_negative_int(text: str) -> int:
    """An integer ≥ 0."""
    return _int(text, 0)


def _int(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0 (durations in s, rates in Hz)."""
    return _float(text, strict=True)


def non_negative_float(text: str) -> float:
    """A finite number ≥ 0."""
    return _float(text, strict=False)


def _float(text: str, *, strict: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0 or (strict and value == 0):
        raise argparse.ArgumentTypeError(f"expected a finite number {'>' if strict else '>='} 0, got {text!r}")
    return value


_DEVICE = re.compile(r"(cpu|mps|cuda(:\d+)?)")


def device(text: str) -> str:
    """``cpu``, ``cuda``, ``cuda:N`` or ``mps`` (whether it is available is checked where it is used)."""
    if not _DEVICE.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected cpu, cuda, cuda:N or mps, got {text!r}")
    return text


def name_list(choices):
    """Type of a comma-separated list of names from ``choices`` (at least one, no empty entries)."""
    def parse(text: str) -> list[str]:
        names = [n.strip() for n in text.split(",")]
        if not any(names) or "" in names:
            raise argparse.ArgumentTypeError(f"expected comma-separated names from {', '.join(choices)}, got {text!r}")
        unknown = [n for n in names if n not in choices]
        if unknown:
            raise argparse.ArgumentTypeError(f"unknown {', '.join(map(repr, unknown))}; choose from {', '.join(choices)}")
        return names
    return parse


def key_value(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` with both parts non-empty."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip() or not value.strip():
        raise argparse.ArgumentTypeError(f"expected MODEL=PATH, got {text!r}")
    return key.strip(), value.strip()


def int_list(text: str) -> tuple[int, ...]:
    """Comma-separated non-negative integers (e.g. epochs)."""
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected non-negative integers, got {text!r}")
    return values
