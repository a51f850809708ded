#!/usr/bin/env bash
# Configures and builds vabs into ./build (Ninja, RelWithDebInfo, ccache when present).
set -euo pipefail
cd "$(dirname "$0")/.."
jobs=${VABS_BUILD_JOBS:-$(nproc)}
# Relative paths in ccache's hashes, so that another clone of the tree reuses the cache.
export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD}
# RelWithDebInfo compiles with -g, and ccache then hashes the working directory too unless told
# not to: without this a fresh clone (CI, quickstart) missed the cache on nearly every file.
export CCACHE_NOHASHDIR=${CCACHE_NOHASHDIR:-1}
if [ ! -f build/build.ninja ]; then
  cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@" >/dev/null
fi
# VABS_BUILD_TARGETS (e.g. "vabs"): build only those; quickstart.sh needs the binary, not the
# test programs (half the build).
if [ -n "${VABS_BUILD_TARGETS:-}" ]; then
  # shellcheck disable=SC2086
  cmake --build build -j "$jobs" --target ${VABS_BUILD_TARGETS}
else
  cmake --build build -j "$jobs"
fi
