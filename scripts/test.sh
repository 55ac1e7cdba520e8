#!/usr/bin/env bash
# Tests: set up (first run only), then run the fast suite (slow tests: add `-m slow`).
# Usage: bash scripts/test.sh [pytest args]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$repo"
exec python -m pytest "$@"
