#!/usr/bin/env bash
# The kitchen policy's play data, regenerated from its committed seed and config (docs/results.md "Skills"):
#   launch_scripts/kitchen_data.sh [EPISODES]   (default 200; about 12 s an episode on 2 cores)
# writes .cache/play/kitchen_EPISODES (MCAP bags, annotations, held-out eval instructions) and imports it to
# .cache/datasets/kitchen_EPISODES, the dataset config/train/kitchen.yaml trains on. Episode i has its own
# RNG stream (seed 0, i), so any worker count gives the same bags; an existing, complete folder is reused.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
episodes="${1:-200}"
play=".cache/play/kitchen_$episodes"
bash launch_scripts/bootstrap.sh
# shellcheck disable=SC1091
source launch_scripts/env.sh
cargo build --release --locked
if [ ! -f "$play/dataset.yaml" ]; then
  (cd tests/harness && python -m kitchen generate --episodes "$episodes" --image-size 32 --seed 0 --workers 2 --out "$ROOT/$play")
fi
./target/release/playfusion dataset import --config "$play/dataset.yaml" --out ".cache/datasets/kitchen_$episodes"
