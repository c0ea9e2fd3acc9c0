#!/usr/bin/env bash
# The two commands of the README:
#   ./dev.sh run [ARGS...]   set everything up, then run the main job (uamtool simulate, defaults)
#   ./dev.sh test [ARGS...]  set everything up, then run the whole test suite
# Set-up is idempotent: a venv in .venv with the pinned packages (constraints.txt), and the
# headless OpenGL libraries MuJoCo renders with (EGL, OSMesa) and headless Chromium (the HTML
# report test) from the OS package manager.
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3

setup_os() {
  local pkgs="libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0 libosmesa6 chromium"
  local missing=""
  for p in $pkgs; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
  [ -z "$missing" ] && return 0
  echo "dev.sh: installing OS packages (headless OpenGL for MuJoCo, Chromium for the report test):$missing" >&2
  local sudo=""; [ "$(id -u)" = 0 ] || sudo="sudo"
  $sudo apt-get update -qq && $sudo apt-get install -y -qq --no-install-recommends $missing >/dev/null
}

setup_venv() {
  local stamp=.venv/.uamtool-installed
  local want; want=$(cat pyproject.toml constraints.txt | sha256sum | cut -c1-16)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then return 0; fi
  [ -x .venv/bin/python ] || "$PY" -m venv .venv
  echo "dev.sh: installing pinned packages into .venv (about 1 minute the first time)" >&2
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -c constraints.txt -e ".[test]"
  echo "$want" > "$stamp"
}

cmd=${1:-run}; shift || true
setup_os
setup_venv
export MUJOCO_GL=${MUJOCO_GL:-egl}
case "$cmd" in
  run)  exec .venv/bin/uamtool simulate "$@" ;;
  test) exec .venv/bin/python -m pytest -n 2 --dist loadfile "$@" ;;
  setup) ;;
  *) echo "usage: ./dev.sh run|test|setup [ARGS...]" >&2; exit 2 ;;
esac
