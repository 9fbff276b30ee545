#!/usr/bin/env bash
# Create/refresh the project environment: .venv + ROS 2 Jazzy + lff_interfaces + `pip install -e .`
#
#   scripts/setup_env.sh            # ROS from the pinned PyPI wheels (default)
#   ROS=system scripts/setup_env.sh # ROS from an apt-installed Jazzy (/opt/ros/jazzy)
#
# Idempotent: every step keeps a stamp (sha256 of its inputs) in $VENV/.lff-stamps and is skipped while
# the stamp matches. Environment knobs: ROS (wheels|system; default: what the venv was made with, else
# wheels), VENV (.venv), BUILD_DIR (build), PYTHON (interpreter for a new venv), ROS_SETUP
# (/opt/ros/jazzy/setup.bash, ROS=system only), JOBS (parallel build jobs).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

VENV="${VENV:-.venv}"
case "$VENV" in /*) ;; *) VENV="$ROOT/$VENV" ;; esac
BUILD_DIR="${BUILD_DIR:-build}"
case "$BUILD_DIR" in /*) ;; *) BUILD_DIR="$ROOT/$BUILD_DIR" ;; esac
IFACE_SRC="$ROOT/src/lff_interfaces"
IFACE_BUILD="$BUILD_DIR/lff_interfaces"
STAMPS="$VENV/.lff-stamps"
ENV_FILE="$VENV/lff-env.sh"
ROS_SETUP="${ROS_SETUP:-/opt/ros/jazzy/setup.bash}"
JOBS="${JOBS:-$(nproc 2>/dev/null || echo 2)}"

T0=$SECONDS

# One setup at a time per tree (several people and CI may share it).
mkdir -p "$BUILD_DIR"
exec 9>"$BUILD_DIR/.setup.lock"
if command -v flock >/dev/null && ! flock -n 9; then
  echo "[setup] waiting for another setup in this tree to finish ..."
  flock 9
fi
log() { printf '[setup %3ds] %s\n' "$((SECONDS - T0))" "$*"; }
die() { printf '[setup] ERROR: %s\n' "$*" >&2; exit 1; }

# The mode the existing venv was made with is the default, so `make test` after
# `make setup ROS=system` does not silently rebuild the venv with wheels.
OLD_MODE=""
if [[ -f "$ENV_FILE" ]]; then OLD_MODE="$(sed -n 's/^LFF_ROS=//p' "$ENV_FILE")"; fi
ROS="${ROS:-${OLD_MODE:-wheels}}"
case "$ROS" in wheels|system) ;; *) die "ROS must be 'wheels' or 'system', not '$ROS'" ;; esac

# A python that re-exec'd itself through the wheels' bootstrapper exports this; inherited, it stops our
# venv's bootstrapper from setting LD_LIBRARY_PATH (see docs/install.md).
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE

# Filter one harmless pip warning of this machine kind's local index mirrors; keep pip's exit code.
pip_install() {
  local rc=0
  "$VENV/bin/python" -m pip install --disable-pip-version-check --no-input -q "$@" 2>&1 \
    | grep -v -e 'is ignored: it is neither a file nor a directory' -e '^Looking in ' || true
  rc=${PIPESTATUS[0]}
  [[ $rc -eq 0 ]] || die "pip install $* failed (exit $rc)"
}

hash_of() {  # hash_of STRING FILE... -> sha256 over the string and the files' names and contents
  local s="$1"; shift
  { printf '%s\n' "$s"; for f in "$@"; do printf '== %s\n' "${f#"$ROOT"/}"; cat "$f"; done; } \
    | sha256sum | cut -d' ' -f1
}
stamp_ok() { [[ -f "$STAMPS/$1" && "$(cat "$STAMPS/$1")" == "$2" ]]; }
stamp_set() { mkdir -p "$STAMPS"; printf '%s\n' "$2" > "$STAMPS/$1"; }

# --- ROS=system: an apt-installed Jazzy must be sourced (we source it if it is not yet) --------------
if [[ "$ROS" == system ]]; then
  if [[ "${ROS_DISTRO:-}" != jazzy ]]; then
    [[ -f "$ROS_SETUP" ]] || die "ROS=system needs a ROS 2 Jazzy install: $ROS_SETUP not found (set ROS_SETUP=...)"
    set +u; # shellcheck disable=SC1090
    source "$ROS_SETUP"; set -u
  fi
  [[ -n "${AMENT_PREFIX_PATH:-}" ]] || die "sourcing $ROS_SETUP did not set AMENT_PREFIX_PATH"
  log "ROS=system: using Jazzy at ${AMENT_PREFIX_PATH}"
fi

# --- 1. the venv ----------------------------------------------------------------------------------------
if [[ -z "${PYTHON:-}" ]]; then
  if [[ "$ROS" == system ]]; then
    PYTHON=/usr/bin/python3   # the interpreter the apt Jazzy was built for
  elif command -v python3.11 >/dev/null; then
    PYTHON=python3.11         # the ROS wheels are cp311
  else
    PYTHON=python3
  fi
fi

venv_ok() {
  [[ -x "$VENV/bin/python" ]] && "$VENV/bin/python" -c 'import sys' >/dev/null 2>&1 || return 1
  [[ "$OLD_MODE" == "$ROS" ]] || return 1
  local want=false; [[ "$ROS" == system ]] && want=true
  grep -qi "^include-system-site-packages *= *$want" "$VENV/pyvenv.cfg"
}
if ! venv_ok; then
  if [[ -e "$VENV" ]]; then
    log "recreating $VENV (mode '${OLD_MODE:-?}' -> '$ROS', or broken)"
    rm -rf "$VENV"
  fi
  command -v "$PYTHON" >/dev/null || die "no Python interpreter '$PYTHON' (set PYTHON=...)"
  "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || die "$PYTHON is $("$PYTHON" -V 2>&1); the project needs Python >= 3.11"
  log "creating $VENV with $("$PYTHON" -V 2>&1) ($(command -v "$PYTHON"))"
  venv_args=()
  [[ "$ROS" == system ]] && venv_args+=(--system-site-packages)
  "$PYTHON" -m venv "${venv_args[@]}" "$VENV" || die "python -m venv failed (Debian/Ubuntu: apt-get install python3-venv)"
  rm -rf "$BUILD_DIR/lff_interfaces"   # configured for the old venv
fi
{
  echo "# written by scripts/setup_env.sh: the mode this venv was made with"
  echo "LFF_ROS=$ROS"
  if [[ "$ROS" == system ]]; then echo "LFF_ROS_SETUP=$ROS_SETUP"; fi
} > "$ENV_FILE"
# `source .venv/setup.bash` puts the venv and its ROS into a shell (scripts/venv_exec.sh does the same).
{
  echo "# written by scripts/setup_env.sh (ROS=$ROS). Source it from bash: source $VENV/setup.bash"
  if [[ "$ROS" == system ]]; then
    echo "[ \"\${ROS_DISTRO:-}\" = jazzy ] || source '$ROS_SETUP'"
    echo "# LD_LIBRARY_PATH, AMENT_PREFIX_PATH, PYTHONPATH, PATH for what lff_interfaces installed here:"
    echo "source '$VENV/share/lff_interfaces/local_setup.bash'"
  else
    echo "# the venv's python re-execs itself with LD_LIBRARY_PATH unless this guard is inherited"
    echo "unset _ROS_WHEELS_BOOTSTRAP_COMPLETE"
  fi
  echo "source '$VENV/bin/activate'"
} > "$VENV/setup.bash"

PY="$VENV/bin/python"
PYVER="$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
[[ "$ROS" == wheels && "$PYVER" != 3.11 ]] && log "WARNING: the pinned ROS wheels are built for CPython 3.11; this venv has $PYVER"

# --- 2. Python dependencies ----------------------------------------------------------------------------
REQS=("$ROOT/requirements/build.txt" "$ROOT/requirements/python.txt" "$ROOT/requirements/build-tools.txt")
[[ "$ROS" == wheels ]] && REQS+=("$ROOT/requirements/ros-wheels.txt")
DEPS_KEY="$(hash_of "mode=$ROS py=$PYVER" "${REQS[@]}")"
if ! stamp_ok deps "$DEPS_KEY"; then
  log "installing pinned Python packages (ROS=$ROS)"
  pip_install -r requirements/build.txt
  if [[ "$ROS" == wheels ]]; then
    pip_install -r requirements/ros-wheels.txt -r requirements/python.txt
  else
    # Keep the system's numpy (the apt ROS message modules are compiled against it): drop our pin and
    # hold pip at the system version so no dependency upgrades it inside the venv.
    grep -v -i '^numpy\b' requirements/python.txt > "$VENV/.python-reqs-system.txt"
    : > "$VENV/.constraints-system.txt"
    if sys_np="$("$PY" -c 'import numpy; print(numpy.__version__)' 2>/dev/null)"; then
      log "keeping the system numpy $sys_np"
      echo "numpy==$sys_np" > "$VENV/.constraints-system.txt"
    else
      grep -i '^numpy\b' requirements/python.txt > "$VENV/.python-reqs-system.txt.np" || true
      cat "$VENV/.python-reqs-system.txt.np" >> "$VENV/.python-reqs-system.txt"
    fi
    pip_install -r "$VENV/.python-reqs-system.txt" -c "$VENV/.constraints-system.txt"
  fi
  stamp_set deps "$DEPS_KEY"
  rm -f "$STAMPS/interfaces" "$STAMPS/project"
else
  log "Python packages up to date"
fi

# --- 3. build tools: system ninja/cmake, else the pinned PyPI ones in the venv ----------------------------
NINJA="$(command -v ninja || true)"
if [[ -z "$NINJA" ]]; then
  [[ -x "$VENV/bin/ninja" ]] || { log "no ninja on PATH: installing it into the venv"; pip_install "$(grep '^ninja==' requirements/build-tools.txt)"; }
  NINJA="$VENV/bin/ninja"
fi
CMAKE="$(command -v cmake || true)"
cmake_too_old() {
  local v; v="$("$1" --version 2>/dev/null | sed -n '1s/^cmake version //p')"
  [[ -z "$v" || "$(printf '%s\n' 3.20 "$v" | sort -V | head -n1)" != 3.20 ]]
}
if [[ -z "$CMAKE" ]] || cmake_too_old "$CMAKE"; then
  [[ -x "$VENV/bin/cmake" ]] || { log "no cmake >= 3.20 on PATH: installing it into the venv"; pip_install "$(grep '^cmake==' requirements/build-tools.txt)"; }
  CMAKE="$VENV/bin/cmake"
fi

# --- 4. lff_interfaces (rosidl, ament_cmake) -> installed into the venv prefix ----------------------------
mapfile -t IFACE_FILES < <(find "$IFACE_SRC" -type f \( -name CMakeLists.txt -o -name package.xml \
  -o -path '*/msg/*' -o -path '*/srv/*' -o -path '*/action/*' -o -path '*/cmake/*' \) | LC_ALL=C sort)
IFACE_KEY="$(hash_of "deps=$DEPS_KEY venv=$VENV cmake=$CMAKE ninja=$NINJA" "${IFACE_FILES[@]}")"
SITE_REL="$("$PY" -c 'import os, sys, sysconfig; print(os.path.relpath(sysconfig.get_path("purelib"), sys.prefix))')"
if ! stamp_ok interfaces "$IFACE_KEY" || [[ ! -f "$VENV/$SITE_REL/lff_interfaces/msg/__init__.py" ]]; then
  if [[ "$ROS" == wheels ]]; then
    export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
  else
    export CMAKE_PREFIX_PATH="$VENV:$AMENT_PREFIX_PATH${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
    export AMENT_PREFIX_PATH="$VENV:$AMENT_PREFIX_PATH"
  fi
  # A cache configured with another venv, cmake or generator cannot be reused.
  CONFIG_KEY="$(hash_of "venv=$VENV cmake=$CMAKE ninja=$NINJA deps=$DEPS_KEY")"
  if [[ -f "$IFACE_BUILD/.lff-config" && "$(cat "$IFACE_BUILD/.lff-config")" != "$CONFIG_KEY" ]]; then
    rm -rf "$IFACE_BUILD"
  fi
  mkdir -p "$IFACE_BUILD"
  cmake_args=(
    -S "$IFACE_SRC" -B "$IFACE_BUILD" -G Ninja -DCMAKE_MAKE_PROGRAM="$NINJA"
    -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF
    -DCMAKE_INSTALL_PREFIX="$VENV"
    -DPython3_EXECUTABLE="$PY"
    -DPYTHON_INSTALL_DIR="$SITE_REL"
  )
  log "configuring lff_interfaces ($IFACE_BUILD)"
  "$CMAKE" "${cmake_args[@]}" > "$IFACE_BUILD.configure.log" 2>&1 \
    || { tail -n 40 "$IFACE_BUILD.configure.log" >&2; die "cmake configure failed, full log: $IFACE_BUILD.configure.log"; }
  printf '%s\n' "$CONFIG_KEY" > "$IFACE_BUILD/.lff-config"
  log "building lff_interfaces (-j$JOBS)"
  "$CMAKE" --build "$IFACE_BUILD" -j "$JOBS" > "$IFACE_BUILD.build.log" 2>&1 \
    || { tail -n 40 "$IFACE_BUILD.build.log" >&2; die "build failed, full log: $IFACE_BUILD.build.log"; }
  "$CMAKE" --install "$IFACE_BUILD" > "$IFACE_BUILD.install.log" 2>&1 \
    || { tail -n 40 "$IFACE_BUILD.install.log" >&2; die "install failed, full log: $IFACE_BUILD.install.log"; }
  stamp_set interfaces "$IFACE_KEY"
  log "lff_interfaces installed into $VENV"
else
  log "lff_interfaces up to date"
fi

# --- 5. the project itself, editable -------------------------------------------------------------------
PROJ_KEY="$(hash_of "deps=$DEPS_KEY" "$ROOT/pyproject.toml")"
if ! stamp_ok project "$PROJ_KEY" || ! compgen -G "$VENV/$SITE_REL/lff-*.dist-info" >/dev/null; then
  log "pip install -e . (lff)"
  pip_install --no-deps --no-build-isolation -e "$ROOT"
  stamp_set project "$PROJ_KEY"
else
  log "lff (editable) up to date"
fi

# --- 6. system tools of the multi-host tests (network namespaces, nftables loss): Debian packages ---------
# Only as root with apt (CI and this kind of machine); elsewhere the multi-host tests skip with a reason.
if [[ $EUID -eq 0 ]] && command -v apt-get >/dev/null 2>&1; then
  missing=()
  command -v ip >/dev/null 2>&1 || missing+=(iproute2)
  command -v nft >/dev/null 2>&1 || missing+=(nftables)
  if ((${#missing[@]})); then
    log "installing Debian packages for the multi-host tests: ${missing[*]}"
    (apt-get install -y --no-install-recommends "${missing[@]}" >/dev/null 2>&1 \
      || { apt-get update >/dev/null 2>&1 && apt-get install -y --no-install-recommends "${missing[@]}" >/dev/null 2>&1; }) \
      || log "could not install ${missing[*]}: the multi-host tests will skip"
  fi
fi

# --- 6b. the live console (lff-console): uPlot from the npm registry (package-lock.json pinned), served from
# src/lff_bringup/console/web/node_modules; and for its browser tests Debian's chromium + chromium-driver -----------
WEB_DIR="$ROOT/src/lff_bringup/console/web"
WEB_KEY="$(hash_of "npm" "$WEB_DIR/package.json" "$WEB_DIR/package-lock.json")"
if ! stamp_ok console-web "$WEB_KEY" || [[ ! -f "$WEB_DIR/node_modules/uplot/dist/uPlot.iife.min.js" ]]; then
  if command -v npm >/dev/null 2>&1; then
    log "npm ci (the console's uPlot; the Foxglove client of its tests) in ${WEB_DIR#"$ROOT"/}"
    (cd "$WEB_DIR" && npm ci --no-audit --no-fund --loglevel=error >/dev/null) || die "npm ci in $WEB_DIR failed"
    stamp_set console-web "$WEB_KEY"
  else
    log "WARNING: no npm on PATH: lff-console cannot serve its plots until \`npm ci\` runs in $WEB_DIR"
  fi
fi
if [[ $EUID -eq 0 ]] && command -v apt-get >/dev/null 2>&1; then
  if ! command -v chromium >/dev/null 2>&1 || ! command -v chromedriver >/dev/null 2>&1; then
    log "installing Debian packages for the console's browser tests: chromium chromium-driver"
    (apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null 2>&1 \
      || { apt-get update >/dev/null 2>&1 && apt-get install -y --no-install-recommends chromium chromium-driver >/dev/null 2>&1; }) \
      || log "could not install chromium: the console's browser tests will skip"
  fi
fi

# --- 7. smoke check -------------------------------------------------------------------------------------
"$ROOT/scripts/venv_exec.sh" python -c '
import rclpy
from rclpy.serialization import serialize_message
from lff_interfaces.msg import ChannelStats, MasterState, PortEnergy, SlaveState
for t in (ChannelStats, MasterState, PortEnergy, SlaveState):
    serialize_message(t())
' || die "smoke check failed: rclpy or lff_interfaces do not import in $VENV"
# --- 8. the core's compiled kernels: compile once into the on-disk cache (src/*/__pycache__), so no node and no
# test compiles later; a second run only loads them (~0.3 s) -------------------------------------------------
"$ROOT/scripts/venv_exec.sh" python -m lff_bringup.offline.lockstep | sed 's/^/[setup] /' \
  || die "the core's kernels did not compile (python -m lff_bringup.offline.lockstep)"
log "done: $VENV is ready (ROS=$ROS, $("$PY" -V 2>&1))"
