#!/usr/bin/env bash
# Every test of the project: bootstrap (idempotent), build, formatters and linters, the Rust tests, then
# the Python harness.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash launch_scripts/bootstrap.sh
# shellcheck disable=SC1091
source launch_scripts/env.sh
cargo build --release --locked
# Formatting and lints (rustfmt.toml, ruff.toml): a diff or a warning fails the run.
cargo fmt --check
cargo clippy --release --locked --all-targets -- -D warnings
ruff check .
ruff format --check .
# The test binaries train policies (learns.rs, multimodality.rs): give them the allocator settings the
# playfusion binary sets for itself (src/util/memory.rs, keep_freed_memory), 1.1x faster training.
MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=2147483647 cargo test --release --locked
# A hung test fails after 25 min (pytest-timeout) and the whole suite stops at 55 min, so a hang is a
# report, not a CI run killed at its limit.
python -m pytest -q --durations=15 --timeout=1500 --session-timeout=3300 tests/harness
