#!/usr/bin/env bash
# The browser test, driving headless Chromium (dashboard_test.mjs) over
#   1. the dashboard of a running local study: `vabs local` on the quick study's DAG with
#      --http 127.0.0.1:0 (an ephemeral loopback port);
#   2. `vabs dashboard` over the results fixture study, in progress and then finished.
# Screenshots land in OUT_DIR.
# usage: tests/browser/run.sh VABS FIXTURE_TOOL OUT_DIR
# Needs node, npm and Debian's chromium (deploy/install_deps.sh test); installs playwright-core
# from package-lock.json with `npm ci` when node_modules is missing. Downloads no browser.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$3"
vabs=$(realpath "$1")
fixture=$(realpath "$2")
out=$(realpath "$3")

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

# 1. A running local study. Its jobs are synthetic hash chains, sized so the study runs for
# some 20 s on two quiet cores (at 400,000 iterations it ended in 5 s, before the page had
# seen a running job): long enough to watch it progress. A job's progress travels with the
# worker's heartbeats, so with the default 1 s a job shorter than that (most of these, on a
# quiet machine) may never show its bar and the test failed now and then; at 250 ms (the
# same 3 s liveness window) every job reports a few times.
sed 's/iterations: 200000/iterations: 1600000/; s/^name: "quick_synthetic"/name: "browser"/' \
  "$here/../../studies/quick_synthetic.textproto" >"$tmp/browser.textproto"
(cd "$tmp" && exec "$vabs" local browser.textproto --workers 2 --db local.db --store store \
   --heartbeat-ms 250 --liveness 12 \
   --http 127.0.0.1:0 --no-progress -v >local.out 2>local.err) &
server=$!
url=""
for _ in $(seq 200); do
  url=$(grep -oE 'dashboard(:| on) http://127\.0\.0\.1:[0-9]+/' "$tmp/local.err" | head -n1 | grep -oE 'http://.*' || true)
  [ -n "$url" ] && break
  kill -0 "$server" 2>/dev/null || break
  sleep 0.1
done
if [ -z "$url" ]; then
  echo "browser test: vabs local did not serve a dashboard:" >&2
  cat "$tmp/local.err" >&2
  exit 1
fi
mkdir -p "$tmp/profile-local"
timeout 120 node "$here/dashboard_test.mjs" local "$url" "$browser" "$out" "$tmp/profile-local"
wait "$server" || { echo "browser test: vabs local failed:" >&2; tail "$tmp/local.err" >&2; exit 1; }
server=""

# 2. The fixture study through `vabs dashboard`.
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
timeout 120 node "$here/dashboard_test.mjs" fixture "$url" "$browser" "$out" "$tmp/profile" "$tmp/finished.db" "$tmp/study.db"
