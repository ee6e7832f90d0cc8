#!/usr/bin/env bash
# The repository as a colcon workspace: builds playfusion_msgs (msg/, ament_cmake) and the node
# (package.xml + Cargo.toml, ament_cargo through colcon-ros-cargo and cargo-ament-build, pinned in
# requirements.lock) into ws/install, so that in a sourced shell (`source ws/install/setup.bash`)
# `ros2 run playfusion playfusion serve ...` finds ws/install/playfusion/lib/playfusion/playfusion.
#
# The node's package is the repository root, and colcon does not look for packages inside a package,
# so both base paths are named. Cargo builds into target/ (ws/build/playfusion links to it), so after
# `cargo build --release` this takes seconds instead of a second full build.
#   bash launch_scripts/colcon_build.sh [extra colcon build arguments]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash launch_scripts/bootstrap.sh
# shellcheck disable=SC1091
source launch_scripts/env.sh
mkdir -p ws/build target
[ -L ws/build/playfusion ] || { rm -rf ws/build/playfusion; ln -s "$ROOT/target" ws/build/playfusion; }
cd ws  # colcon-ros-cargo writes .cargo/config.toml here
colcon --log-base log build --base-paths "$ROOT" "$ROOT/msg" --build-base build --install-base install \
  --event-handlers console_cohesion- --cargo-args --release "$@"
echo "colcon_build: installed into ws/install; source ws/install/setup.bash, then: ros2 run playfusion playfusion --help"
