#!/usr/bin/env bash
# LeRobot 0.4.4 in its own venv (it pins torch < 2.11; the project uses 2.13), from launch_scripts/lerobot.lock:
#   .cache/lerobot-venv -> ~/.cache/playfusion/venvs/lerobot-<lock hash> (PLAYFUSION_VENV_CACHE as in bootstrap.sh),
# built once per machine and lock, then linked; a second run takes a second.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3.11}"; command -v "$PY" >/dev/null || PY=python3
lock_sum="$(sha256sum launch_scripts/lerobot.lock | cut -d' ' -f1)"
cache_root="${PLAYFUSION_VENV_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/playfusion/venvs}"
if [ "$cache_root" = off ]; then venv="$ROOT/.cache/lerobot-venv.own"; else venv="$cache_root/lerobot-${lock_sum:0:16}"; fi
mkdir -p "$(dirname "$venv")" .cache
(
  flock 9
  if [ "$(cat "$venv/.lock.sha256" 2>/dev/null)" != "$lock_sum" ]; then
    echo "[lerobot_env] installing LeRobot from launch_scripts/lerobot.lock into $venv (a few GB, once)" >&2
    [ -x "$venv/bin/python" ] || "$PY" -m venv "$venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -r launch_scripts/lerobot.lock
    "$venv/bin/python" -c "import lerobot.datasets.lerobot_dataset"
    echo "$lock_sum" > "$venv/.lock.sha256"
  fi
) 9>"$(dirname "$venv")/.lerobot.lock"
if [ "$(readlink .cache/lerobot-venv 2>/dev/null)" != "$venv" ]; then
  rm -rf .cache/lerobot-venv
  ln -s "$venv" .cache/lerobot-venv
fi
