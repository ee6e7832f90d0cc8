#!/usr/bin/env bash
# The real-time chunking measurements (docs/realtime-chunking.md "Real-time chunking"): one checkpoint, blend modes x
# injected inference delays, closed loop in the kitchen sim, 21 held-out single-task episodes for the
# main cells (0 and 200 ms) and 7 for the others. Resumable: a cell whose results.json exists is skipped.
# Usage: bash launch_scripts/rtc_matrix.sh CHECKPOINT OUT_DIR
# RTC_CELLS="mode delay_ms episodes; ..." runs other cells (the training-time variant ran
# "inpaint 0 21; inpaint 200 21; linear 200 21").
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CKPT="$(realpath "$1")"; OUT="$(realpath -m "$2")"
source "$ROOT/launch_scripts/env.sh"
cd "$ROOT/tests/harness"
cell() {  # mode delay_ms episodes
  local dir="$OUT/${1}_${2}ms"
  [ -f "$dir/results.json" ] && return 0
  python -m kitchen eval --checkpoint "$CKPT" --instructions "$ROOT/tests/data/kitchen_play/eval_instructions.yaml" --mode single \
    --episodes "$3" --timeout-s 30 --image-size 32 --blend "$1" --inference-delay-ms "$2" --out "$dir" > "$dir.log" 2>&1
}
mkdir -p "$OUT"
CELLS="${RTC_CELLS:-linear 0 21; inpaint 0 21; linear 200 21; inpaint 200 21; none 200 21; ensemble 200 21;
  linear 400 7; inpaint 400 7; linear 100 7; inpaint 100 7}"
IFS=';' read -ra cellspecs <<< "$CELLS"
for cellspec in "${cellspecs[@]}"; do
  # shellcheck disable=SC2086
  cell $cellspec
done
