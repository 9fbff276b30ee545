#!/usr/bin/env bash
# Run the test suite in the venv: scripts/run_tests.sh [PYTEST ARGS...]
# Picks a ROS_DOMAIN_ID (1..101) for this run so concurrent runs and other ROS traffic on the machine
# do not cross-talk (LFF_TEST_ROS_DOMAIN_ID=N forces one; fixtures may still override per test).
# pytest's exit code 5 (no tests collected) is a failure here: a tree without tests is a defect.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

if [[ -n "${LFF_TEST_ROS_DOMAIN_ID:-}" ]]; then
  ROS_DOMAIN_ID="$LFF_TEST_ROS_DOMAIN_ID"
else
  ns="$(date +%N)"
  ROS_DOMAIN_ID=$(( ($$ * 7919 + 10#$ns / 1000) % 101 + 1 ))
fi
export ROS_DOMAIN_ID
echo "[test] ROS_DOMAIN_ID=$ROS_DOMAIN_ID"

rc=0
"$ROOT/scripts/venv_exec.sh" python -m pytest -q -p no:cacheprovider --durations=20 "$@" || rc=$?
if [[ $rc -eq 5 ]]; then
  echo "[test] ERROR: pytest collected no tests (exit 5). A tree with no tests is a defect; failing." >&2
fi
exit "$rc"
