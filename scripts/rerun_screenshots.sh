#!/usr/bin/env bash
# Opens each Rerun recording in the 0.36.3 web viewer under headless Chromium and saves what
# a person sees (with the recording's own blueprint) as a PNG:
#
#   bash scripts/rerun_screenshots.sh OUT_DIR FILE.rrd...
#
# Needs `chromium` (Debian), rerun-sdk 0.36.3 and websocket-client (installed once into
# RERUN_PY, default ~/.cache/mumi/rerun-py). Each screenshot is OUT_DIR/<file stem>.png,
# taken WAIT_S seconds (default 25) after the page opened (scripts/screenshot.py).
set -euo pipefail
out=$1
shift
py=${RERUN_PY:-$HOME/.cache/mumi/rerun-py}
source "$(dirname "$0")/apt.sh"
apt_ensure rerun-screenshots chromium curl
if [ ! -f "$py/.ready" ]; then
  python3 -m pip install --quiet --target "$py" rerun-sdk==0.36.3 websocket-client==1.9.2
  touch "$py/.ready"
fi
mkdir -p "$out"
logs=$(mktemp -d)
port=9877
web=9091
for rrd in "$@"; do
  name=$(basename "$rrd" .rrd)
  "$py/rerun_sdk/rerun_cli/rerun" --serve-web --port "$port" --web-viewer-port "$web" --hide-welcome-screen "$rrd" \
    >"$logs/$name.viewer.log" 2>&1 &
  pid=$!
  # The viewer is up once its page answers.
  for _ in $(seq 1 60); do
    curl -sf "http://127.0.0.1:$web/" >/dev/null && break
    sleep 0.5
  done
  url="http://127.0.0.1:$web/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A$port%2Fproxy"
  PYTHONPATH="$py" python3 "$(dirname "$0")/screenshot.py" "$url" "$out/$name.png" "${WAIT_S:-25}"
  kill "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
  echo "rerun: $rrd -> $out/$name.png"
done
