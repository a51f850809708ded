#!/usr/bin/env bash
# The browser test: serves a study in progress with `vabs dashboard` on an ephemeral loopback
# port, drives headless Chromium over it (dashboard_test.mjs), saves screenshots in OUT_DIR.
# usage: tests/browser/run.sh VABS FIXTURE_TOOL OUT_DIR
# Needs node, npm and Debian's chromium (deploy/install_deps.sh test); installs playwright-core
# from package-lock.json with `npm ci` when node_modules is missing. Downloads no browser.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
vabs=$1
fixture=$2
out=$3
mkdir -p "$out"

for tool in node npm; do
  command -v "$tool" >/dev/null || { echo "browser test: $tool not found; run deploy/install_deps.sh test" >&2; exit 1; }
done
browser=${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}
[ -n "$browser" ] || { echo "browser test: chromium not found; run deploy/install_deps.sh test" >&2; exit 1; }
if [ ! -d "$here/node_modules/playwright-core" ]; then
  (cd "$here" && npm ci --no-audit --no-fund --loglevel=error)
fi

tmp=$(mktemp -d)
server=""
cleanup() {
  if [ -n "$server" ]; then kill "$server" 2>/dev/null || true; wait "$server" 2>/dev/null || true; fi
  rm -rf "$tmp"
}
trap cleanup EXIT

"$fixture" "$tmp/study.db" --cilrs-seeds 3   # a study in progress
"$fixture" "$tmp/finished.db"                # the same study once finished
"$vabs" dashboard "$tmp/study.db" --http 127.0.0.1:0 --poll-ms 300 >"$tmp/dashboard.out" 2>"$tmp/dashboard.err" &
server=$!
url=""
for _ in $(seq 100); do
  url=$(sed -n 's/^dashboard: //p' "$tmp/dashboard.out")
  [ -n "$url" ] && break
  kill -0 "$server" 2>/dev/null || break
  sleep 0.1
done
if [ -z "$url" ]; then
  echo "browser test: vabs dashboard did not start:" >&2
  cat "$tmp/dashboard.err" >&2
  exit 1
fi
mkdir -p "$tmp/profile"
timeout 120 node "$here/dashboard_test.mjs" "$url" "$browser" "$out" "$tmp/finished.db" "$tmp/study.db" "$tmp/profile"
