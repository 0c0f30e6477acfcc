#!/usr/bin/env bash
# Each documented install line of the Python package (every extra of crates/python/pyproject.toml,
# `python3 -m pip install './crates/python[EXTRA]'`) in its own clean virtual environment holding
# only what that line installs, then the imports its examples and tools make (the tools' own lazy
# imports included), so that an extra that misses a dependency fails here, not twenty minutes
# into a user's run. The `rl` line also runs examples/sb3_residual.py --smoke, the whole training
# pipeline at a tiny budget. The package is built once (`pip wheel`, the same PEP 517 build the
# install line runs) and each venv installs that wheel with the extra: the same packages as the
# line, without building the crate once per extra.
#
# Usage: scripts/check_extras.sh [EXTRA...]   (default: every extra of pyproject.toml)
# Env:   PYTHON   the interpreter the venvs are made from (default python3)
#        RL_PYTEST  set to 1: after the rl venv's checks, add pytest to it and run
#                 crates/python/tests/test_rl.py there (CI: the SB3 tests, with torch installed once)
#        EXTRAS_DIR  where the venvs go (default ${TMPDIR:-/tmp}/ibuvs-extras); pip's cache makes
#                 a rerun cheap (torch is large).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
DIR="${EXTRAS_DIR:-${TMPDIR:-/tmp}/ibuvs-extras}"
export PIP_DISABLE_PIP_VERSION_CHECK=1

extras=("$@")
if [ ${#extras[@]} -eq 0 ]; then
    mapfile -t extras < <("$PYTHON" -c 'import tomllib; print("\n".join(tomllib.load(open("crates/python/pyproject.toml", "rb"))["project"]["optional-dependencies"]))')
fi

# What each extra's examples and tools import (the package's own lazy imports included).
imports_of() {
    case "$1" in
        gym) echo 'import gymnasium as gym, ibuvs, ibuvs.gym; gym.make("ibuvs/EyeToHand-v0").reset(seed=0)' ;;
        ray) echo 'import ray, ibuvs, ibuvs.sweep, ibuvs.benchmark' ;;
        tune) echo 'import optuna, cmaes, matplotlib, matplotlib.pyplot, optuna.visualization.matplotlib, ibuvs, ibuvs.tune, ibuvs.table5_search' ;;
        tune-ray) echo 'import optuna, cmaes, matplotlib, matplotlib.pyplot, ray, ray.tune, ray.tune.schedulers, ray.tune.search.optuna, ibuvs.tune' ;;
        rl) echo 'import gymnasium, stable_baselines3, torch, matplotlib, matplotlib.pyplot, pandas, ibuvs, ibuvs.gym, ibuvs.benchmark' ;;
        test) echo 'import pytest, gymnasium, ray, ray.tune, optuna, cmaes, matplotlib, jsonschema, ibuvs' ;;
        *) echo "unknown extra: $1 (add its imports to scripts/check_extras.sh)" >&2; return 1 ;;
    esac
}

mkdir -p "$DIR"
rm -rf "$DIR/wheel"
t0=$(date +%s)
"$PYTHON" -m pip wheel --quiet --no-deps --wheel-dir "$DIR/wheel" ./crates/python
wheel=$(ls "$DIR"/wheel/ibuvs-*.whl)
echo "--- built $(basename "$wheel") in $(($(date +%s) - t0)) s"

failed=()
for extra in "${extras[@]}"; do
    venv="$DIR/$extra"
    t0=$(date +%s)
    rm -rf "$venv"
    "$PYTHON" -m venv "$venv"
    line="python3 -m pip install './crates/python[$extra]'"
    echo "--- [$extra] clean venv: $line"
    code=$(imports_of "$extra")
    if "$venv/bin/python" -m pip install --quiet "ibuvs[$extra] @ file://$wheel" &&
        "$venv/bin/python" -c "$code" &&
        { [ "$extra" != rl ] ||
            "$venv/bin/python" examples/sb3_residual.py --smoke --out "$venv/rl_smoke"; }; then
        echo "--- [$extra] passed in $(($(date +%s) - t0)) s ($("$venv/bin/python" -m pip list --format=freeze | wc -l) packages)"
        if [ "$extra" = rl ] && [ "${RL_PYTEST:-0}" = 1 ]; then
            t1=$(date +%s)
            if "$venv/bin/python" -m pip install --quiet pytest &&
                "$venv/bin/python" -m pytest -q -p no:cacheprovider crates/python/tests/test_rl.py; then
                echo "--- [rl] test_rl.py passed in its venv in $(($(date +%s) - t1)) s"
            else
                failed+=("rl (test_rl.py)")
            fi
        fi
    else
        echo "--- [$extra] FAILED after $(($(date +%s) - t0)) s"
        failed+=("$extra")
    fi
done
if [ ${#failed[@]} -gt 0 ]; then
    echo "extras failing in a clean venv: ${failed[*]}"
    exit 1
fi
echo "every extra passed in its own clean venv: ${extras[*]}"
