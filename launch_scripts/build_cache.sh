#!/usr/bin/env bash
# A machine-level seed for target/, shared by this machine's checkouts as bootstrap.sh shares the venv.
# Compiling the ~800 dependency crates takes 15-17 min on a 2-core machine; a new checkout that starts
# from a seed compiles little more than playfusion itself. Cargo still judges every output: the seed is a
# starting point, never trusted as up to date. A new checkout's sources are newer than every output in
# the seed, so playfusion and its build script are always rebuilt from them.
#
# Usage (sourced env.sh first):
#   build_cache.sh restore   before the first build of a checkout that has no target/: copies the seed in
#   build_cache.sh save      after a successful build and test build: stores target/ as the seed, when
#                            this key has none yet (keeps the newest two keys)
# The key is Cargo.lock, the Rust toolchain and the venv whose libtorch torch-sys links (torch-sys never
# re-runs its build script, so a seed is only valid for the libtorch path it was built against: env.sh
# therefore names the venv by its real path, the same for every checkout of one lock).
# PLAYFUSION_BUILD_CACHE: the seeds' folder (default ~/.cache/playfusion/targets), or `off`.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
log() { printf '[build cache] %s\n' "$*"; }
cache_root="${PLAYFUSION_BUILD_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/playfusion/targets}"
[ "$cache_root" = off ] && exit 0
: "${VIRTUAL_ENV:?build_cache.sh: source launch_scripts/env.sh first}"
torch_lib="$VIRTUAL_ENV/lib/python3.11/site-packages/torch/lib"
key="$({ cat Cargo.lock; rustc -vV; echo "$torch_lib"; } | sha256sum | cut -c1-16)"
seed="$cache_root/$key"

case "${1:-}" in
  restore)
    if [ -e target ]; then
      exit 0
    elif [ -d "$seed" ]; then
      log "target/ from the seed $seed (cargo rebuilds what is stale)"
      cp -a --reflink=auto "$seed" target
    else
      log "no seed for this Cargo.lock, toolchain and libtorch yet: a cold build (the test command stores one)"
    fi
    ;;
  save)
    [ -d "$seed" ] && exit 0
    # Only a target/ built against this venv's libtorch alone: torch-sys records the path it linked.
    linked="$(sed -n 's/^cargo:libtorch_lib=//p' target/release/build/torch-sys-*/output 2>/dev/null | sort -u)"
    if [ "$linked" != "$torch_lib" ]; then
      log "not stored: target/ links libtorch at '${linked:-nothing}', this venv's is $torch_lib"
      exit 0
    fi
    mkdir -p "$cache_root"
    (
      flock 9
      [ -d "$seed" ] && exit 0
      tmp="$cache_root/.partial.$$"
      rm -rf "$tmp"
      cp -a --reflink=auto target "$tmp"
      mv "$tmp" "$seed"
      log "stored target/ ($(du -sh "$seed" | cut -f1)) as the seed $seed"
      # Keep the newest two keys.
      find "$cache_root" -mindepth 1 -maxdepth 1 -type d ! -name '.partial.*' -printf '%T@ %p\n' \
        | sort -rn | tail -n +3 | cut -d' ' -f2- | xargs -r rm -rf
    ) 9>"$cache_root/.lock"
    ;;
  *)
    echo "build_cache.sh: usage: build_cache.sh restore|save (see the comment at its top)" >&2
    exit 2
    ;;
esac
