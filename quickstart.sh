#!/usr/bin/env bash
# One command: installs what vabs needs, builds it and runs the quick study in local two-core
# mode, ending in its table of results and where the HTML report and the dashboard are.
set -euo pipefail
cd "$(dirname "$0")"
deploy/install_deps.sh run
VABS_BUILD_TARGETS=vabs deploy/build.sh
mkdir -p out
./build/vabs local studies/quick.textproto --workers 2 --db out/quick.db --store out/store
./build/vabs report out/quick.db --html out/quick.html
echo
echo "HTML report (charts): out/quick.html"
echo "dashboard:            ./build/vabs dashboard out/quick.db --http 127.0.0.1:8080   (then open http://127.0.0.1:8080/)"
model=$(ls out/store/*/policy.ckpt 2>/dev/null | head -1 || true)
if [ -n "$model" ]; then
  echo "watch a policy drive: ./build/vabs drive $model --density empty --route 3 --out drive.avi"
fi
