#!/usr/bin/env bash
# One command: installs what the tests need, builds vabs and runs the whole test suite.
set -euo pipefail
cd "$(dirname "$0")"
deploy/install_deps.sh test
deploy/build.sh
# A bounded fuzz run of every libFuzzer target (fuzz/): 10 s each; exit 1 on a finding.
fuzz/run_all.sh 10
# The gtest suites, the e2e tests (real processes), the Slurm, k8s and browser tests. Last, so
# that its summary closes the output.
cd build
ctest --output-on-failure -j "$(nproc)" --timeout 600
