#!/usr/bin/env bash
# Run a command inside the project environment: scripts/venv_exec.sh python -m pytest ...
# Sources $VENV/setup.bash (written by scripts/setup_env.sh): activates the venv; ROS=wheels: clears an
# inherited _ROS_WHEELS_BOOTSTRAP_COMPLETE; ROS=system: sources Jazzy and the venv's lff_interfaces hooks.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-.venv}"
case "$VENV" in /*) ;; *) VENV="$ROOT/$VENV" ;; esac
[[ $# -gt 0 ]] || { echo "usage: $0 COMMAND [ARGS...]" >&2; exit 2; }
[[ -f "$VENV/setup.bash" ]] || { echo "$VENV is not set up: run 'make setup'" >&2; exit 1; }
set +u
# shellcheck disable=SC1091
source "$VENV/setup.bash"
set -u
exec "$@"
