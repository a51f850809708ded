#!/usr/bin/env bash
# One command: installs what the tests need, builds vabs and runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")"
deploy/install_deps.sh test
deploy/build.sh
cd build
ctest --output-on-failure -j "$(nproc)" --timeout 600
# A bounded fuzz run of every libFuzzer target (fuzz/): 15 s each; exit 1 on a finding.
cd .. && fuzz/run_all.sh 15
