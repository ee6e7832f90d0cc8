#!/usr/bin/env bash
# The main job, end to end on this machine (docs/setup.md "What the demo does"):
#   1. set up (bootstrap.sh: Debian packages, .venv, playfusion_msgs) and build (cargo build --release);
#   2. closed loop (default): the bundled kitchen policy (config/policies/kitchen.safetensors) drives the
#      Franka Kitchen simulator over ROS 2; three instructions it never saw in training are sent one
#      after another; a live line shows the node and each task; writes runs/demo/closed_loop/rollout.gif,
#      commanded_vs_measured.png and summary.json (tests/harness/demo_closed_loop.py);
#   3. with --replay instead: import the bundled play recordings (tests/data/kitchen_play), train the small
#      demo policy (config/train/demo.yaml, about 100 s; reused when its inputs are unchanged, --retrain
#      forces a new run), serve it and replay the held-out recording in place of the robot; writes
#      runs/demo/replay/commanded_vs_recorded.png and summary.json (tests/harness/demo_replay.py).
# Usage: launch_scripts/demo.sh [--replay [--retrain] [--rate R]] [--checkpoint FILE]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
retrain=0; rate=1.0; mode=closed_loop; checkpoint=config/policies/kitchen.safetensors
while [ $# -gt 0 ]; do
  case "$1" in
    --replay) mode=replay ;;
    --retrain) retrain=1 ;;
    --rate) rate="${2:?--rate needs a value}"; shift ;;
    --checkpoint) checkpoint="${2:?--checkpoint needs a file}"; shift ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "demo.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
  shift
done
t0=$(date +%s)
step() { printf '\n[demo %4ds] %s\n' "$(( $(date +%s) - t0 ))" "$*"; }

step "set-up and build"
bash launch_scripts/bootstrap.sh
# shellcheck disable=SC1091
source launch_scripts/env.sh
bash launch_scripts/build_cache.sh restore
cargo build --release --locked
pf=./target/release/playfusion

if [ "$mode" = closed_loop ]; then
  step "closed loop: $checkpoint drives the kitchen simulator; three unseen instructions"
  python tests/harness/demo_closed_loop.py --checkpoint "$checkpoint" --out runs/demo/closed_loop
  step "done: runs/demo/closed_loop/rollout.gif, commanded_vs_measured.png, summary.json"
  exit 0
fi

step "importing the bundled play data (tests/data/kitchen_play)"
"$pf" dataset import --config tests/data/kitchen_play/dataset.yaml --out .cache/datasets/kitchen_play

run=runs/demo
inputs="$(cat config/train/demo.yaml config/model/kitchen_demo.yaml tests/data/kitchen_play/annotations.yaml target/release/playfusion | sha256sum | cut -d' ' -f1)"
if [ "$retrain" = 0 ] && [ -f "$run/checkpoints/last.safetensors" ] && [ "$(cat "$run/.inputs.sha256" 2>/dev/null)" = "$inputs" ]; then
  step "reusing the demo policy in $run (same config, data and binary; --retrain to train anew)"
else
  step "training the demo policy (config/train/demo.yaml) into $run"
  rm -rf "$run"
  "$pf" train --config config/train/demo.yaml
  echo "$inputs" > "$run/.inputs.sha256"
fi

step "serving it and replaying the held-out recording in place of the robot"
python tests/harness/demo_replay.py --checkpoint "$run/checkpoints/last.safetensors" --out "$run/replay" --rate "$rate"
step "done: $run/replay/commanded_vs_recorded.png, $run/training.png, $run/replay/summary.json"
