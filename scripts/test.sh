#!/usr/bin/env bash
# The test command of the README: installs what the tests need (the Rerun SDK whose CLI and
# Python reader check saved .rrd files, pinned to the crate's version), then runs every test.
set -euo pipefail
cd "$(dirname "$0")/.."
"${VS_PYTHON:-python3}" -m pip install --quiet --disable-pip-version-check rerun-sdk==0.36.3
cargo test --workspace
