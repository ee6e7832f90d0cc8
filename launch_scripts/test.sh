#!/usr/bin/env bash
# Every test of the project: bootstrap (idempotent), build, the Rust tests, then the Python harness.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash launch_scripts/bootstrap.sh
# shellcheck disable=SC1091
source launch_scripts/env.sh
cargo build --release --locked
cargo test --release --locked
python -m pytest -q --durations=12 tests/harness
