#!/usr/bin/env bash
# Starts the policy node: launch_scripts/serve.sh CHECKPOINT [NODE_CONFIG] [serve options] [--ros-args ...]
# e.g. launch_scripts/serve.sh .cache/demo/demo_policy.safetensors config/node/franka_fr3.yaml
#      launch_scripts/serve.sh config/policies/kitchen.safetensors config/node/kitchen_sim.yaml \
#        --completion-detector config/policies/kitchen.completion.safetensors
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$ROOT/launch_scripts/env.sh"
checkpoint="${1:?usage: serve.sh CHECKPOINT [NODE_CONFIG] [--ros-args ...]}"; shift
config="$ROOT/config/node/franka_fr3.yaml"
if [ $# -gt 0 ] && [ "${1#--}" = "${1}" ]; then config="$1"; shift; fi
exec "$ROOT/target/release/playfusion" serve --config "$config" --checkpoint "$checkpoint" "$@"
