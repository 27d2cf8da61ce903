#!/usr/bin/env bash
# The demo: run the chain's existing steps on a sample scene in DIR (default work/demo).
set -euo pipefail
DIR="${1:-work/demo}"
BIN="$(dirname "$0")/../.venv/bin"
rm -rf "$DIR"
"$BIN/skyplan" init "$DIR"
