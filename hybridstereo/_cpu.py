"""What this CPU can do for the learned track, detected once: model name, vector features, bf16.

PyTorch's oneDNN runs bfloat16 convolutions only with AVX-512 (BW, VL and DQ) or AVX-NE-CONVERT;
elsewhere (e.g. AMD Zen 2/3, AVX2 only) a bf16 convolution raises, and bf16 training there was
measured 8.5× slower than fp32. bf16 pays off with AMX-BF16 tiles (the project's Xeons: 2.3× faster
network inference than fp32, STATUS.md). So ``precision="auto"`` means bf16 exactly when the CPU has
AMX-BF16, else fp32, and an explicit ``"bf16"`` on a CPU without bf16 convolutions
raises :class:`UnsupportedPrecisionError` naming the missing feature.

``HYBRIDSTEREO_NO_BF16=1`` makes any CPU behave as one without bf16 (to exercise the fp32 path of
tests and tools on an AVX-512 machine).
"""

from __future__ import annotations

import functools
import os
import platform
from dataclasses import dataclass

PRECISIONS = ("auto", "fp32", "bf16")
NO_BF16_ENV = "HYBRIDSTEREO_NO_BF16"
#: CPU flags (``/proc/cpuinfo`` names) that decide the precision, in the order reports print them.
FLAGS_OF_INTEREST = ("avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_bf16", "amx_bf16",
                     "avx_ne_convert")
_AVX512_BF16_CONV = ("avx512bw", "avx512vl", "avx512dq")


class UnsupportedPrecisionError(RuntimeError):
    """A precision this CPU (or device) cannot run; the message names the missing feature."""


def _env_disables_bf16() -> bool:
    return os.environ.get(NO_BF16_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _read_proc_cpuinfo() -> tuple[str, frozenset[str]]:
    model, flags = "", frozenset()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and not model:
                    model = value.strip()
                elif key in ("flags", "Features") and not flags:
                    flags = frozenset(value.split())
                if model and flags:
                    break
    except OSError:
        pass
    return model, flags


def _torch_flags() -> frozenset[str]:
    """Flags inferred from PyTorch where ``/proc/cpuinfo`` is not there (macOS, Windows)."""
    try:
        import torch
    except ImportError:
        return frozenset()
    capability = torch.backends.cpu.get_cpu_capability().lower()  # "default", "avx2", "avx512", …
    flags = set()
    if capability in ("avx2", "avx512"):
        flags |= {"avx2", "fma"}
    if capability == "avx512":
        flags |= {"avx512f", *_AVX512_BF16_CONV}
    return frozenset(flags)


@dataclass(frozen=True)
class CpuInfo:
    """The CPU the process runs on.

    Attributes
    ----------
    model : str
        Model name as ``lscpu`` prints it (e.g. ``"AMD EPYC"``).
    machine : str
        ``platform.machine()`` (``"x86_64"``, ``"aarch64"``, …).
    flags : frozenset of str
        CPU feature flags (``/proc/cpuinfo`` names); empty where unknown.
    bf16_disabled : bool
        ``HYBRIDSTEREO_NO_BF16`` was set when the CPU was detected.
    """

    model: str
    machine: str
    flags: frozenset
    bf16_disabled: bool = False

    @property
    def has_avx512(self) -> bool:
        return "avx512f" in self.flags

    @property
    def has_amx_bf16(self) -> bool:
        return "amx_bf16" in self.flags

    def missing_bf16_features(self) -> str | None:
        """Why bf16 convolutions cannot run here (None when they can)."""
        if self.bf16_disabled:
            return f"bf16 is disabled by {NO_BF16_ENV}=1"
        if self.machine in ("x86_64", "AMD64", "i386", "i686"):
            if "avx_ne_convert" in self.flags or all(f in self.flags for f in _AVX512_BF16_CONV):
                return None
            missing = [f for f in _AVX512_BF16_CONV if f not in self.flags]
            return (f"this CPU ({self.model or 'unknown model'}) lacks {', '.join(missing)} (and avx_ne_convert), "
                    "which oneDNN's bf16 convolutions need")
        if "bf16" in self.flags:  # aarch64 reports BF16 support as "bf16"
            return None
        return f"this CPU ({self.model or self.machine}) reports no bf16 support"

    @property
    def bf16_convolutions(self) -> bool:
        """bf16 convolutions run (they may still be slow without AMX)."""
        return self.missing_bf16_features() is None

    @property
    def fast_bf16(self) -> bool:
        """bf16 is worth choosing automatically: AMX-BF16 tiles are there (and bf16 is not disabled)."""
        return self.bf16_convolutions and self.has_amx_bf16

    def describe(self) -> str:
        """One line for logs and reports, e.g. ``"AMD EPYC (x86_64): avx2 fma; no avx512, no amx_bf16"``."""
        have = [f for f in FLAGS_OF_INTEREST if f in self.flags]
        lack = [f for f in ("avx512f", "amx_bf16") if f not in self.flags]
        text = f"{self.model or 'unknown CPU'} ({self.machine}): {' '.join(have) or 'no flags known'}"
        if lack:
            text += "; no " + ", no ".join(lack)
        if self.bf16_disabled:
            text += f"; bf16 off ({NO_BF16_ENV})"
        return text

    def as_dict(self) -> dict:
        """``cpu_model``, ``cpu_flags`` (the flags of interest, space-separated) and ``bf16`` for metadata."""
        return {"cpu_model": self.model, "cpu_flags": " ".join(f for f in FLAGS_OF_INTEREST if f in self.flags),
                "bf16": "fast" if self.fast_bf16 else ("slow" if self.bf16_convolutions else "no")}


@functools.lru_cache(maxsize=2)
def _detect(bf16_disabled: bool) -> CpuInfo:
    model, flags = _read_proc_cpuinfo()
    if not flags:
        flags = _torch_flags()
    return CpuInfo(model=model or platform.processor(), machine=platform.machine(), flags=flags,
                   bf16_disabled=bf16_disabled)


def cpu_info() -> CpuInfo:
    """The CPU of this process (detected once; ``HYBRIDSTEREO_NO_BF16`` is read at each call)."""
    return _detect(_env_disables_bf16())


def resolve_precision(precision: str, device="cpu") -> str:
    """``"fp32"`` or ``"bf16"`` for ``precision`` in ``{"auto", "fp32", "bf16"}`` on ``device``.

    ``"auto"``: bf16 on a CPU with AMX-BF16 or a CUDA device that supports bf16, else fp32.
    ``"bf16"`` where it cannot run raises :class:`UnsupportedPrecisionError` (use ``"fp32"``).
    """
    if precision not in PRECISIONS:
        from .learned import ModelSettingsError

        raise ModelSettingsError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    if precision == "fp32":
        return "fp32"
    kind = getattr(device, "type", str(device).split(":")[0])
    if kind == "cuda":
        import torch

        supported = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        if precision == "bf16" and not supported:
            raise UnsupportedPrecisionError(f"precision='bf16': device {device} does not support bfloat16; "
                                            "use precision='fp32'")
        return "bf16" if supported else "fp32"
    cpu = cpu_info()
    if precision == "auto":
        return "bf16" if cpu.fast_bf16 else "fp32"
    missing = cpu.missing_bf16_features()
    if missing is not None:
        raise UnsupportedPrecisionError(f"precision='bf16' cannot run: {missing}; use precision='fp32' "
                                        "(or 'auto', which picks bf16 only where the CPU has AMX-BF16)")
    return "bf16"
