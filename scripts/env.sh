#!/usr/bin/env bash
# Create or reuse the project's virtual environment and install what it needs.
# Sourced by scripts/demo.sh and scripts/test.sh; safe to run again (a stamp skips
# reinstalling while pyproject.toml is unchanged).
#   HYBRIDSTEREO_VENV   venv folder (default: <repo>/.venv)
#   HYBRIDSTEREO_TORCH  torch requirement installed first (default: torch==2.13.0, the CPU
#                       build on the project's machines; e.g. "torch" elsewhere)
#   PYTHON              interpreter used to create the venv (default: python3)
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${HYBRIDSTEREO_VENV:-$repo/.venv}"
torch_spec="${HYBRIDSTEREO_TORCH:-torch==2.13.0}"
if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating virtual environment $venv"
  "${PYTHON:-python3}" -m venv "$venv"
fi
stamp="$venv/.hybridstereo-setup-stamp"
want="$(cat "$repo/pyproject.toml" | sha256sum | cut -c1-16) $torch_spec"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing $torch_spec and hybridstereo[dev] into $venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check "$torch_spec"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -e "$repo[dev]"
  # compile the main job's Numba kernels now (cached on disk): the first demo / simulate then starts warm
  OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}" MPLBACKEND=Agg "$venv/bin/python" -m hybridstereo._warmup 2>/dev/null \
    || echo "[setup] warm-up failed (kernels will compile on first use)"
  echo "$want" > "$stamp"
fi
export PATH="$venv/bin:$PATH"
export MPLBACKEND=Agg
# OpenMP threads (torch, Numba's omp layer) spin while they wait; when another process holds a core
# that spin makes 2 threads far slower than 1 (measured: ActiveEventNet 10.3 s vs 0.86 s, census SGM
# 48 ms vs 12 ms with a nice-19 job on the other core). Sleeping waits are robust on shared CPUs, and
# ONNX Runtime's thread pool needs them: with ACTIVE, torch's idle threads spin beside it (the seeded
# network in ONNX Runtime 489 vs 313 ms, benchmarks/seeded.py, AMD EPYC AVX2, 2 threads), so
# predict(runtime="auto") then keeps torch.
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
# glibc malloc: keep freed memory for reuse instead of returning it to the kernel. With the defaults every
# tensor above 32 MiB (a full-resolution activation at 346x260) is a fresh mmap whose pages all fault on first
# touch: measured with benchmarks/seeded.py (2 threads, AMD EPYC Zen 3) the seeded network with its seed
# 376 -> 269 ms, ActiveEventNet 377 -> 321 ms (ONNX Runtime), 524 -> 394 ms (torch). The process keeps its
# peak memory. Other C libraries ignore these variables.
export MALLOC_MMAP_THRESHOLD_="${MALLOC_MMAP_THRESHOLD_:-1073741824}"
export MALLOC_TRIM_THRESHOLD_="${MALLOC_TRIM_THRESHOLD_:-4294967296}"
