#!/usr/bin/env bash
# Open a recording in the real Rerun viewer without a display and save a screenshot of the
# default layout: the viewer runs under Xvfb on Mesa's software Vulkan (llvmpipe).
#
#   apt-get install -y xvfb mesa-vulkan-drivers      # once (Debian)
#   tools/viewer_screenshot.sh out/case4.rrd out/case4.png [1600x900]
#
# The viewer loads the whole file, lays out the default blueprint, takes the screenshot and
# quits (exit code 0); a file it cannot read makes it fail.
set -euo pipefail
rrd=${1:?usage: viewer_screenshot.sh FILE.rrd OUT.png [WIDTHxHEIGHT]}
png=${2:?usage: viewer_screenshot.sh FILE.rrd OUT.png [WIDTHxHEIGHT]}
size=${3:-1600x900}
command -v xvfb-run > /dev/null || { echo "xvfb-run not found (apt-get install xvfb)" >&2; exit 2; }
viewer=(rerun)
command -v rerun > /dev/null || viewer=(python -m rerun)
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}
timeout 300 xvfb-run -a -s "-screen 0 1920x1080x24" "${viewer[@]}" "$rrd" \
    --screenshot-to "$png" --window-size "$size" > "$png.log" 2>&1 || { tail -5 "$png.log" >&2; exit 1; }
test -s "$png" && echo "screenshot: $png"
