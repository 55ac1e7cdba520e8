"""CPU detection and precision resolution (bf16 only where the CPU runs it, and fast only with AMX)."""

import os

import pytest

import hybridstereo
from hybridstereo import CpuInfo, UnsupportedPrecisionError, cpu_info, resolve_precision
from hybridstereo import _cpu
from hybridstereo.learned import ModelSettingsError

ZEN3 = CpuInfo("AMD EPYC", "x86_64", frozenset({"avx2", "fma", "sse4_2"}))
SKYLAKE = CpuInfo("Intel Xeon Gold 6148", "x86_64", frozenset({"avx2", "fma", "avx512f", "avx512bw", "avx512vl",
                                                                "avx512dq"}))
SAPPHIRE_RAPIDS = CpuInfo("Intel Xeon Platinum 8488C", "x86_64",
                          SKYLAKE.flags | {"avx512_bf16", "amx_bf16", "amx_tile"})
GRAVITON3 = CpuInfo("Neoverse-V1", "aarch64", frozenset({"asimd", "bf16", "sve"}))


@pytest.fixture
def on_cpu(monkeypatch):
    def use(info: CpuInfo):
        monkeypatch.setattr(_cpu, "cpu_info", lambda: info)
    return use


@pytest.mark.parametrize("info, auto, bf16_runs", [(ZEN3, "fp32", False), (SKYLAKE, "fp32", True),
                                                   (SAPPHIRE_RAPIDS, "bf16", True), (GRAVITON3, "fp32", True)])
def test_auto_is_bf16_exactly_with_amx(on_cpu, info, auto, bf16_runs):
    on_cpu(info)
    assert resolve_precision("auto") == auto
    assert resolve_precision("fp32") == "fp32"
    if bf16_runs:
        assert resolve_precision("bf16") == "bf16"
    else:
        with pytest.raises(UnsupportedPrecisionError, match="avx512bw, avx512vl, avx512dq.*use precision='fp32'"):
            resolve_precision("bf16")


def test_avx_ne_convert_runs_bf16_without_avx512(on_cpu):
    on_cpu(CpuInfo("Intel Core Ultra", "x86_64", ZEN3.flags | {"avx_ne_convert"}))
    assert resolve_precision("bf16") == "bf16" and resolve_precision("auto") == "fp32"


def test_override_makes_any_cpu_a_no_bf16_one(monkeypatch):
    monkeypatch.setenv("HYBRIDSTEREO_NO_BF16", "1")
    info = cpu_info()
    assert info.bf16_disabled and not info.bf16_convolutions and not info.fast_bf16
    assert resolve_precision("auto") == "fp32"
    with pytest.raises(UnsupportedPrecisionError, match="HYBRIDSTEREO_NO_BF16"):
        resolve_precision("bf16")
    assert "bf16 off" in info.describe() and info.as_dict()["bf16"] == "no"
    monkeypatch.setenv("HYBRIDSTEREO_NO_BF16", "0")
    assert not cpu_info().bf16_disabled


def test_unknown_precision_is_a_settings_error():
    with pytest.raises(ModelSettingsError, match="precision must be one of"):
        resolve_precision("fp16")


def test_this_cpu_is_described():
    info = cpu_info()
    assert info is cpu_info()  # detected once
    assert info.machine and info.describe().startswith(info.model or "unknown CPU")
    if info.machine == "x86_64":
        assert info.flags, "no CPU flags read on x86_64"
    # the shipped torch agrees with our detection of AVX-512
    import torch

    capability = torch.backends.cpu.get_cpu_capability()
    if info.machine == "x86_64" and "ATEN_CPU_CAPABILITY" not in os.environ:
        assert (capability == "AVX512") == (info.has_avx512 and "avx512bw" in info.flags), capability


def test_describe_names_missing_features():
    assert ZEN3.describe() == "AMD EPYC (x86_64): avx2 fma; no avx512f, no amx_bf16"
    assert SAPPHIRE_RAPIDS.as_dict() == {"cpu_model": "Intel Xeon Platinum 8488C",
                                         "cpu_flags": "avx2 fma avx512f avx512bw avx512vl avx512dq avx512_bf16 amx_bf16",
                                         "bf16": "fast"}
    assert SKYLAKE.as_dict()["bf16"] == "slow" and ZEN3.as_dict()["bf16"] == "no"


def test_public_names():
    for name in ("CpuInfo", "UnsupportedPrecisionError", "cpu_info", "resolve_precision"):
        assert name in hybridstereo.__all__
