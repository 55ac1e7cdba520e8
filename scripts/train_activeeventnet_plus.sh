#!/usr/bin/env bash
# Train the shipped ActiveEventNet+ weights (causal ETC over T = 3 bins); resumable like train_activeeventnet.sh.
set -euo pipefail
MODEL=activeeventnet_plus RUN=${RUN:-runs/activeeventnet_plus} exec "$(dirname "$0")/train_activeeventnet.sh" \
    --num-bins 3 --temporal-cell etc "$@"
