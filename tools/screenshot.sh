#!/usr/bin/env bash
# Headless screenshot of a recording in rerun's native viewer (no display needed).
#
#   tools/screenshot.sh RECORDING.rrd OUT.png [WIDTHxHEIGHT] [BLUEPRINT.rbl]
#
# Needs Vulkan on the CPU: `apt-get install -y mesa-vulkan-drivers` (lavapipe). Uses the viewer
# binary shipped in the rerun-sdk wheel; analytics and the viewer's config/cache go to a temporary
# directory that is removed afterwards. A blueprint file (.rbl, same application id) overrides the
# recording's default blueprint, e.g. to show another tab.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
rrd="${1:?usage: $0 RECORDING.rrd OUT.png [WIDTHxHEIGHT] [BLUEPRINT.rbl]}"
out="${2:?usage: $0 RECORDING.rrd OUT.png [WIDTHxHEIGHT] [BLUEPRINT.rbl]}"
size="${3:-1400x900}"
rbl="${4:-}"
python="${PYTHON:-$here/.venv/bin/python}"
bin="$("$python" -c 'import pathlib, rerun_cli; print(pathlib.Path(rerun_cli.__file__).parent / "rerun")')"
[[ -x "$bin" ]] || { echo "rerun viewer binary not found at $bin" >&2; exit 2; }
[[ -f "$rrd" ]] || { echo "no such recording: $rrd" >&2; exit 2; }
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
export HOME="$tmp" XDG_CONFIG_HOME="$tmp/config" XDG_CACHE_HOME="$tmp/cache" XDG_DATA_HOME="$tmp/data"
export RERUN_ANALYTICS=0 RERUN_ANALYTICS_DISABLED=1
"$bin" analytics disable >/dev/null 2>&1 || true
args=(--headless --window-size "$size" --screenshot-to "$out" "$rrd")
[[ -n "$rbl" ]] && args+=("$rbl")
"$bin" "${args[@]}"
echo "wrote $out"
