#!/usr/bin/env bash
# vabs-coordinator must load neither libtorch, OpenCV nor anything of the simulator: the
# whole point of the executable is a coordinator process without them. Reads the loader's view
# (ldd: every shared library the process maps), and runs it once.
set -euo pipefail
exe=$1
libs=$(ldd "$exe")
if grep -Ei 'torch|libc10|opencv|gomp' <<<"$libs"; then
  echo "FAIL: $exe loads the libraries above; the coordinator must link neither torch nor OpenCV" >&2
  exit 1
fi
"$exe" --version | grep -q '^vabs-coordinator ' || { echo "FAIL: $exe --version" >&2; exit 1; }
# Its usage is that of `vabs coordinator`.
"$exe" --help | grep -q -- '--noop-jobs' || { echo "FAIL: $exe --help lacks --noop-jobs" >&2; exit 1; }
echo "ok: $exe maps $(wc -l <<<"$libs") shared libraries, none of torch or OpenCV"
