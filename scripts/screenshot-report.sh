#!/usr/bin/env bash
# Renders DIR/report/index.html in headless Chromium to DIR/report/screenshot.png, for a person to look at.
# Needs Debian's chromium (apt-get install chromium); graphviz (dot) renders the controller graphs.
set -euo pipefail
dir=${1:?usage: scripts/screenshot-report.sh RUN_DIR}
command -v chromium >/dev/null || { echo "chromium is missing: apt-get install -y chromium" >&2; exit 1; }
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking \
  --disable-component-update --disable-sync --user-data-dir="$profile" --window-size=1300,3600 \
  --screenshot="$dir/report/screenshot.png" "file://$(realpath "$dir")/report/index.html" 2>/dev/null
echo "$dir/report/screenshot.png"
