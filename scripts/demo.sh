#!/usr/bin/env bash
# Main job: set up (first run only), then run the demo on data the library makes itself.
# Usage: bash scripts/demo.sh [--out DIR]   (default DIR: out/demo)
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/env.sh"
cd "$repo"
if [[ " $* " != *" --out "* ]]; then set -- --out out/demo "$@"; fi
exec hybridstereo demo "$@"
