#!/usr/bin/env bash
# Train the shipped ActiveEventNet weights on the default simulated dataset, on CPU.
# Resumable: rerun the same command to continue from RUN/checkpoint.pt (each run stops after BUDGET).
#   DATA=data/sim_default RUN=runs/activeeventnet BUDGET=60m scripts/train_activeeventnet.sh
# max_disp 96: the DAVIS346 rig has f·B ≈ 20 px·m, so 96 px covers every depth beyond 0.21 m.
set -euo pipefail
PY=${PY:-.venv/bin/python}
DATA=${DATA:-data/sim_default}
RUN=${RUN:-runs/activeeventnet}
BUDGET=${BUDGET:-60m}
MODEL=${MODEL:-activeeventnet}
[ -d "$DATA/train" ] || "$PY" -m hybridstereo simulate-dataset --out "$DATA"
"$PY" -m hybridstereo train --data "$DATA" --out "$RUN" --model "$MODEL" --max-disp 96 --precision auto \
    --threads "${THREADS:-2}" --crop-schedule "0:128x256,2000:256x320" --budget "$BUDGET" "$@"
echo "best weights so far: $RUN/best.safetensors (copy to hybridstereo/weights/$MODEL.safetensors to ship)"
