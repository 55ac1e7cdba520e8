#!/usr/bin/env bash
# One prepared GPU training run from a compact precomputed cache (no dataset, h5py or OpenCV needed there).
# Prepare on the CPU machine (writes CACHE/{train,val}):
#   .venv/bin/python -m hybridstereo train --data data/sim_default --cache CACHE --out /tmp/prep --budget 0steps [...]
# then on the GPU machine:  CACHE=... RUN=... WINDOW_US=50000 scripts/train_gpu.sh [--model activeeventnet_plus]
# Checkpoints every 60 s into RUN; rerun to resume. Multi-GPU: NPROC=4 scripts/train_gpu.sh
set -euo pipefail
PY=${PY:-python}
CACHE=${CACHE:?set CACHE to the precomputed cache folder}
RUN=${RUN:-runs/gpu}
"$PY" -m torch.distributed.run --standalone --nproc-per-node "${NPROC:-1}" -m hybridstereo train \
    --data "$CACHE" --cache "$CACHE" --out "$RUN" --window-us "${WINDOW_US:?set WINDOW_US (bin length, µs)}" \
    --max-disp 96 --checkpoint-every 60 --budget "${BUDGET:-8m}" --device auto "$@"
