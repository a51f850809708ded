#!/usr/bin/env bash
# Installs the Debian packages vabs needs (idempotent; skips apt when all are present).
# usage: deploy/install_deps.sh [run|test]   ("test" adds what the test suite needs)
set -euo pipefail
mode=${1:-run}

packages=(
  build-essential cmake ninja-build ccache pkg-config git
  libzmq3-dev cppzmq-dev libprotobuf-dev protobuf-compiler
  libsqlite3-dev sqlite3 libeigen3-dev libopencv-dev
  libcli11-dev nlohmann-json3-dev libcpp-httplib-dev
  libopenblas0-pthread
  # The learning job kinds (jobs/): CPU libtorch; OpenBLAS above keeps it off the reference
  # BLAS; oneDNN's headers for the inference path that calls the library libtorch's
  # convolutions run on; zstd compresses dataset shards.
  libtorch-dev libdnnl-dev libzstd-dev
)
if [ "$mode" = "test" ]; then
  packages+=(libgtest-dev parallel python3-yaml slurmctld slurmd slurm-client munge)
  # vabs bench train compares the C++ trainer with the same model in Debian's PyTorch.
  packages+=(python3-torch)
  # The libFuzzer targets (fuzz/run_all.sh): clang and its sanitizer runtimes.
  packages+=(clang libclang-rt-14-dev)
  # The browser test (tests/browser): Debian's chromium, driven from node by playwright-core.
  packages+=(chromium)
  command -v node >/dev/null || packages+=(nodejs)
  command -v npm >/dev/null || packages+=(npm)
fi

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
echo "vabs: installing ${missing[*]}" >&2
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
