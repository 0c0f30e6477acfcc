#!/usr/bin/env bash
# The viewer screenshot of the README and the docs' home page (docs/assets/viewer.jpg), taken
# headless from a real run: eth_cam2 saved as a recording, then the Rerun viewer (the pip
# package's, the SDK's version) opened on it in a virtual X server (Xvfb) with Mesa's software
# Vulkan (lavapipe), and its own `--screenshot-to`.
#
# Needs: Debian's xvfb, mesa-vulkan-drivers, libvulkan1, imagemagick; rerun-sdk==0.36.3 on PATH.
# Usage: scripts/docs/screenshot.sh [SECONDS]   (the run's duration; default the scenario's)
set -euo pipefail
cd "$(dirname "$0")/../.."
rrd=out/eth_cam2_screenshot.rrd
args=(--scenario eth_cam2 --rerun save --rrd "$rrd")
[ $# -gt 0 ] && args+=(--duration "$1")
cargo run --quiet --bin testbed -- "${args[@]}"
display=:$((90 + RANDOM % 100))
Xvfb "$display" -screen 0 1600x1000x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill "$xvfb" 2>/dev/null || true' EXIT
sleep 2
mkdir -p "${TMPDIR:-/tmp}/ibuvs-xdg" && chmod 700 "${TMPDIR:-/tmp}/ibuvs-xdg"
# A port of its own: the viewer also serves gRPC, and 9876 may be another run's.
DISPLAY=$display XDG_RUNTIME_DIR="${TMPDIR:-/tmp}/ibuvs-xdg" WGPU_BACKEND=vulkan \
    timeout 120 rerun --port $((20000 + RANDOM % 10000)) --window-size 1600x1000 \
    --screenshot-to out/viewer_screenshot.png "$rrd" >/dev/null 2>&1 || true
test -s out/viewer_screenshot.png
mkdir -p docs/assets
convert out/viewer_screenshot.png -resize 1600x -quality 85 docs/assets/viewer.jpg
echo "wrote docs/assets/viewer.jpg from $rrd"
