#!/usr/bin/env bash
# Installs what the tests need on a fresh Debian machine, then runs the whole test suite.
# Used by CI (.ci/run) and by developers alike. Safe to run again: installed tools are skipped.
# Arguments, if any, replace the default `--workspace --no-fail-fast` of `cargo test`
# (e.g. `scripts/test.sh -p planeforge-core --test scene`).
set -euo pipefail
cd "$(dirname "$0")/.."
export DEBIAN_FRONTEND=noninteractive

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

# Runs a command with its output kept aside, shown only when it fails.
quiet() {
  local log
  log="$(mktemp)"
  if ! "$@" >"$log" 2>&1; then
    echo "failed: $*" >&2
    tail -n 40 "$log" >&2
    rm -f "$log"
    return 1
  fi
  rm -f "$log"
}

# --- Debian packages -------------------------------------------------------------------------
need_apt=()
# COLMAP (3.8 on Debian 12, CPU only): `planeforge sfm` tests and model round trips.
command -v colmap >/dev/null 2>&1 || need_apt+=(colmap)
# Chromium: browser tests of the labelling UI (driven by playwright-core).
command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || need_apt+=(chromium)
# Node and npm, to install playwright-core.
command -v npm >/dev/null 2>&1 || need_apt+=(nodejs npm)
# Slurm and munge: the one-node cluster of `planeforge batch submit --slurm`'s test, started
# and stopped by the test itself through scripts/slurm-local.sh (needs root, as CI runs).
{ command -v slurmctld && command -v slurmd && command -v sbatch; } >/dev/null 2>&1 || need_apt+=(slurm-wlm)
command -v munged >/dev/null 2>&1 || need_apt+=(munge)
# pip, to install pycolmap (the independent cross-check reader).
python3 -m pip --version >/dev/null 2>&1 || need_apt+=(python3-pip)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "== installing ${need_apt[*]} (apt)"
  quiet $SUDO apt-get update -q
  quiet $SUDO apt-get install -y -q -o DPkg::Lock::Timeout=300 --no-install-recommends "${need_apt[@]}"
fi

# --- npm: playwright-core into the repository's own (git-ignored) node_modules ----------------
if [ ! -f node_modules/playwright-core/package.json ]; then
  echo "== installing playwright-core (npm)"
  quiet npm install --prefix "$PWD" --no-save --no-audit --no-fund --no-package-lock playwright-core
fi
export NODE_PATH="$PWD/node_modules${NODE_PATH:+:$NODE_PATH}"
PLANEFORGE_CHROMIUM="${PLANEFORGE_CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}"
export PLANEFORGE_CHROMIUM

# --- pip: pycolmap ------------------------------------------------------------------------------
if ! python3 -c "import pycolmap" >/dev/null 2>&1; then
  echo "== installing pycolmap (pip)"
  # Debian's own Python refuses system-wide installs without this; other Pythons ignore it.
  PIP_BREAK_SYSTEM_PACKAGES=1 quiet python3 -m pip install --no-input -q pycolmap
fi

# --- tests --------------------------------------------------------------------------------------
if ! command -v cargo >/dev/null 2>&1 && [ -f "$HOME/.cargo/env" ]; then
  # shellcheck disable=SC1091
  . "$HOME/.cargo/env"
fi
# The tools above are installed now: tests that need one fail instead of skipping when it is missing.
export CI="${CI:-true}"
if [ $# -eq 0 ]; then set -- --workspace --no-fail-fast; fi
echo "== cargo test $*"
cargo test "$@"
