#!/usr/bin/env bash
# Run a command inside the project environment: scripts/venv_exec.sh python -m pytest ...
# A bare command name is looked up in $VENV/bin first. ROS=wheels: clears an inherited
# _ROS_WHEELS_BOOTSTRAP_COMPLETE so the venv's bootstrapper sets LD_LIBRARY_PATH for *this* venv.
# ROS=system: sources the apt Jazzy (if not yet) and the venv's lff_interfaces environment hooks.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${VENV:-.venv}"
case "$VENV" in /*) ;; *) VENV="$ROOT/$VENV" ;; esac
[[ $# -gt 0 ]] || { echo "usage: $0 COMMAND [ARGS...]" >&2; exit 2; }
[[ -f "$VENV/lff-env.sh" ]] || { echo "$VENV is not set up: run 'make setup'" >&2; exit 1; }

LFF_ROS=wheels LFF_ROS_SETUP=/opt/ros/jazzy/setup.bash
# shellcheck disable=SC1091
source "$VENV/lff-env.sh"
if [[ "$LFF_ROS" == system ]]; then
  set +u
  # shellcheck disable=SC1090
  [[ "${ROS_DISTRO:-}" == jazzy ]] || source "$LFF_ROS_SETUP"
  # shellcheck disable=SC1091
  source "$VENV/share/lff_interfaces/local_setup.bash"
  set -u
else
  unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
fi
export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH"
cmd="$1"; shift
[[ "$cmd" != */* && -x "$VENV/bin/$cmd" ]] && cmd="$VENV/bin/$cmd"
exec "$cmd" "$@"
