#!/usr/bin/env bash
# One command: installs what vabs needs, builds it and runs the quick study in local two-core
# mode, ending in its table of results.
set -euo pipefail
cd "$(dirname "$0")"
deploy/install_deps.sh run
deploy/build.sh
mkdir -p out
./build/vabs local studies/quick.textproto --workers 2 --db out/quick.db --store out/store
./build/vabs report out/quick.db
