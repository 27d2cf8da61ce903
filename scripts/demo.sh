#!/usr/bin/env bash
# The demo until `skyplan demo` exists: run the chain's existing steps on a sample scene.
set -euo pipefail
DIR="${1:-work/demo}"
BIN="$(dirname "$0")/../.venv/bin"
rm -rf "$DIR"
"$BIN/skyplan" init "$DIR" --scene pavilion
"$BIN/skyplan" run "$DIR"
