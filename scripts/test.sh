#!/usr/bin/env bash
# The test command of the README: installs what the tests need (the Rerun SDK whose CLI and
# Python reader check saved .rrd files, pinned to the crate's version; urdfdom's URDF tools), then
# runs every test: cargo's, then the Python package's (pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
"${VS_PYTHON:-python3}" -m pip install --quiet --disable-pip-version-check rerun-sdk==0.36.3
# urdfdom's check_urdf and urdf_to_graphviz (Debian liburdfdom-tools): the standard URDF parser
# crates/robot/tests/standard_urdf.rs reads the MICO's URDF with. Installed when missing, as root
# through apt-get (a fresh Debian has no sudo), else with `sudo -n`; if that fails the test says how.
if ! command -v check_urdf >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
    as_root=()
    [ "$(id -u)" -eq 0 ] || as_root=(sudo -n)
    { "${as_root[@]}" apt-get update -qq &&
        "${as_root[@]}" env DEBIAN_FRONTEND=noninteractive \
            apt-get install -y -qq --no-install-recommends liburdfdom-tools; } ||
        echo "scripts/test.sh: could not install liburdfdom-tools (standard_urdf.rs will fail)" >&2
fi
cargo test --workspace
# The Python package: its pinned build and test dependencies (the tune extra's optuna, cmaes,
# matplotlib and Ray Tune for tests/test_tune.py; jsonschema for tests/test_schema.py, which
# validates the shipped scenario files against schema/), the package itself
# (maturin, dev profile, in this target/: only pyo3, numpy and vs-python compile), then pytest.
"${VS_PYTHON:-python3}" -m pip install --quiet --disable-pip-version-check \
    maturin==1.16.0 numpy==2.4.6 gymnasium==1.4.0 pytest==9.2.0 "ray[tune]==2.61.0" \
    optuna==5.1.0 cmaes==0.13.1 matplotlib==3.11.2 jsonschema==4.26.0
"${VS_PYTHON:-python3}" -m pip install --quiet --disable-pip-version-check --no-build-isolation \
    ./crates/python
"${VS_PYTHON:-python3}" -m pytest -q -p no:cacheprovider crates/python/tests
