#!/usr/bin/env bash
# Idempotent set-up of everything playfusion needs on a fresh Debian 12 machine:
#   Debian packages (C toolchain, OSMesa for MuJoCo rendering, DejaVu fonts for plots, Gloo's headers
#   for the c10d binding: build.rs, OpenSSL's headers for DDS security and the keystore tooling,
#   FFmpeg's libraries and headers with libclang for ffmpeg-next's bindings: LeRobotDataset videos;
#   libavdevice for torchcodec, LeRobot's video decoder in the tests; Chromium for the annotation
#   page's browser test),
#   a project-local Python venv (.venv) from launch_scripts/requirements.lock,
#   the playfusion_msgs ROS 2 interface package (msg/) built with colcon from PyPI wheels.
# A second run checks stamps and finishes in seconds without changing anything.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
log() { printf '[bootstrap] %s\n' "$*"; }

# 1. Debian packages, only when missing.
need=()
for pkg in build-essential pkg-config libssl-dev libosmesa6 fonts-dejavu-core libgloo-dev \
  libavcodec-dev libavformat-dev libavutil-dev libswscale-dev libclang-dev libavdevice59 chromium gdb; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  log "installing Debian packages: ${need[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi
command -v cargo >/dev/null || [ -x "$HOME/.cargo/bin/cargo" ] || { echo "bootstrap: no Rust toolchain (cargo) found; install rustup first" >&2; exit 1; }
# The test command runs rustfmt and clippy: the default rustup profile has them; a minimal one does not.
if command -v rustup >/dev/null && ! { cargo fmt --version && cargo clippy --version; } >/dev/null 2>&1; then
  log "adding the rustfmt and clippy components"
  rustup component add rustfmt clippy
fi

# 2. Python venv from the lock file (re-installed only when the lock changes).
#    A new checkout links .venv to a venv this machine already built from the same lock, if there is
#    one (PLAYFUSION_VENV_CACHE, default ~/.cache/playfusion/venvs/<lock hash>): installing the ~6 GB of
#    wheels takes many minutes, a link none. PLAYFUSION_VENV_CACHE=off gives the checkout its own venv.
PY="${PYTHON:-python3.11}"; command -v "$PY" >/dev/null || PY=python3
lock_sum="$(sha256sum launch_scripts/requirements.lock | cut -d' ' -f1)"
install_venv() { # install_venv DIR: a venv with every locked package, stamped with the lock's hash
  if [ ! -x "$1/bin/python" ]; then
    log "creating $1 with $($PY --version)"
    "$PY" -m venv "$1"
  fi
  if [ "$(cat "$1/.lock.sha256" 2>/dev/null)" != "$lock_sum" ]; then
    log "installing Python packages from launch_scripts/requirements.lock into $1 (torch brings ~4.7 GB)"
    "$1/bin/python" -m pip install -q --disable-pip-version-check --no-deps -r launch_scripts/requirements.lock
    echo "$lock_sum" > "$1/.lock.sha256"
  fi
}
cache_root="${PLAYFUSION_VENV_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/playfusion/venvs}"
if [ ! -e .venv ] && [ "$cache_root" != off ]; then
  shared="$cache_root/${lock_sum:0:16}"
  mkdir -p "$cache_root"
  (flock 9; install_venv "$shared") 9>"$cache_root/.lock"
  ln -s "$shared" .venv
  log "linked .venv -> $shared (built from this lock)"
fi
install_venv .venv

# 3. The wheels' CMake exports name their builder's paths; point those at this venv.
py_include="$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
np_include="$(.venv/bin/python -c 'import numpy, os; print(os.path.join(os.path.dirname(numpy.__file__), "_core", "include"))')"
link() { # link TARGET NAME
  if [ "$(readlink "$2" 2>/dev/null)" != "$1" ]; then
    mkdir -p "$(dirname "$2")"; ln -sfn "$1" "$2"; log "linked $2 -> $1"
  fi
}
link "$py_include" /opt/python/cp311-cp311/include/python3.11
link "$np_include" /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include

# 4. playfusion_msgs with colcon (rebuilt only when msg/ changes).
msg_sum="$(cat msg/package.xml msg/CMakeLists.txt msg/msg/*.msg msg/action/*.action | sha256sum | cut -d' ' -f1)"
if [ "$(cat msg_build/.msg.sha256 2>/dev/null)" != "$msg_sum" ] || [ ! -f msg_build/install/setup.bash ]; then
  log "building msg/ (playfusion_msgs) with colcon"
  rm -rf msg_build; mkdir -p msg_build
  (
    # shellcheck disable=SC1091
    source launch_scripts/env.sh
    cd msg_build
    colcon build --base-paths "$ROOT/msg" --event-handlers console_cohesion- >colcon.log 2>&1 \
      || { cat colcon.log >&2; echo "bootstrap: colcon build of msg/ failed (log above)" >&2; exit 1; }
  )
  echo "$msg_sum" > msg_build/.msg.sha256
fi
# 5. The browser test's driver (playwright-core, pinned in tests/browser/package-lock.json; it drives
#    Debian's Chromium and downloads no browser of its own).
if [ "$(cat tests/browser/node_modules/.lock.sha256 2>/dev/null)" != "$(sha256sum tests/browser/package-lock.json | cut -d' ' -f1)" ]; then
  log "installing tests/browser (playwright-core) with npm ci"
  npm ci --prefix tests/browser --no-audit --no-fund >/dev/null
  sha256sum tests/browser/package-lock.json | cut -d' ' -f1 > tests/browser/node_modules/.lock.sha256
fi

# 6. LeRobot's own environment, for the LeRobotDataset tests and the side-by-side benchmark.
bash launch_scripts/lerobot_env.sh
log "ready: source launch_scripts/env.sh to build (cargo build --release) and run"
