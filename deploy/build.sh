#!/usr/bin/env bash
# Configures and builds vabs into ./build (Ninja, RelWithDebInfo, ccache when present).
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${VABS_BUILD_JOBS:-$(nproc)}
# Relative paths in ccache's hashes, so that another clone of the tree reuses the cache.
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD}
if [ ! -f build/build.ninja ]; then
  cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@" >/dev/null
fi
cmake --build build -j "$jobs"
