#!/usr/bin/env bash
# The main job until the ROS node lands: set up, build, then train PlayFusion on generated play, save and
# reload the checkpoint, sample a chunk for each instruction and plot them (.cache/demo/).
# Extra arguments go to `playfusion demo` (see `playfusion demo --help`).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash launch_scripts/bootstrap.sh
# shellcheck disable=SC1091
source launch_scripts/env.sh
cargo build --release --locked
./target/release/playfusion demo "$@"
