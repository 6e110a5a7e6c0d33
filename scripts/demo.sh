#!/usr/bin/env bash
# The main job: simulate the paper's 110-image speed sweep, analyse it in
# batch, and print the calibration table. Outputs go under ./runs/demo/.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/scripts/bootstrap.sh"
BM="$ROOT/.venv/bin/blurmeter"
OUT="$ROOT/runs/demo"
"$BM" simulate dataset "$OUT/dataset" --levels 0:1:0.1 --per-level 10 --seed 1 --workers 2
"$BM" batch "$OUT/dataset" --workers 2 --out "$OUT/batch"
