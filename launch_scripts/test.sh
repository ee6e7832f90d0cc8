#!/usr/bin/env bash
# Every test of the project: bootstrap (idempotent), build, formatters and linters, the API docs, the Rust
# tests, then the Python harness (which includes the docs check, tests/harness/test_docs.py).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash launch_scripts/bootstrap.sh
# shellcheck disable=SC1091
source launch_scripts/env.sh
# A new checkout starts from this machine's seed of target/ when it has one (build_cache.sh).
bash launch_scripts/build_cache.sh restore
cargo build --release --locked
# Formatting and lints (rustfmt.toml, ruff.toml): a diff or a warning fails the run.
cargo fmt --check
cargo clippy --release --locked --all-targets -- -D warnings
ruff check .
ruff format --check .
# The API docs build without a warning (broken intra-doc links, unclosed tags).
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --release --locked
cargo test --release --locked --no-run
bash launch_scripts/build_cache.sh save
cargo test --release --locked
# A hung test fails after 25 min (pytest-timeout) and the whole suite stops at 55 min, so a hang is a
# report, not a CI run killed at its limit.
python -m pytest -q --durations=15 --timeout=1500 --session-timeout=3300 tests/harness
