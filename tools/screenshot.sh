#!/usr/bin/env bash
# Headless screenshots of a recording in rerun's native viewer (no display needed).
#
#   tools/screenshot.sh RECORDING.rrd OUT_PREFIX
#
# writes OUT_PREFIX-overlay.png (tab 0, airspeed timeline) and OUT_PREFIX-signals.png (tab 1,
# time timeline), each at 1400x900 points, with the cursor at the end. Needs Vulkan on the CPU:
# `apt-get install -y mesa-vulkan-drivers`. See `flutterwatch screenshot --help` for the options.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
rrd="${1:?usage: $0 RECORDING.rrd OUT_PREFIX}"
prefix="${2:?usage: $0 RECORDING.rrd OUT_PREFIX}"
fw="${FLUTTERWATCH:-$here/.venv/bin/flutterwatch}"
"$fw" screenshot "$rrd" "$prefix-overlay.png" --tab 0 --timeline airspeed
"$fw" screenshot "$rrd" "$prefix-signals.png" --tab 1 --timeline time
