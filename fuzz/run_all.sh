#!/usr/bin/env bash
# Builds the libFuzzer targets with clang in their own build folder and runs each for a
# bounded time from the committed seed corpus (fuzz/corpus/<target>/). Exit 1 on the first
# crash, leak, sanitizer report or timeout, naming the input that caused it.
#
# usage: fuzz/run_all.sh [SECONDS_PER_TARGET (default 20)] [BUILD_DIR (default build-fuzz)]
# Reproduce a finding: build-fuzz/fuzz/<target> build-fuzz/fuzz-findings/<target>-crash-...
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-20}
build=${2:-build-fuzz}
targets=(fuzz_study_textproto fuzz_key_files fuzz_envelope fuzz_shard fuzz_checkpoint)

command -v clang++ >/dev/null || { echo "run_all.sh: clang++ not found (apt-get install clang)" >&2; exit 1; }
if [ ! -f "$build/build.ninja" ]; then
  cmake -S . -B "$build" -G Ninja -DVABS_FUZZ=ON -DVABS_BUILD_TESTS=OFF \
    -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
    >/dev/null
fi
cmake --build "$build" -j "${VABS_BUILD_JOBS:-$(nproc)}" --target fuzz_all

findings=$build/fuzz-findings
mkdir -p "$findings"
work=$(mktemp -d /tmp/vabs_fuzz_XXXXXX)
trap 'rm -rf "$work"' EXIT
for t in "${targets[@]}"; do
  # New inputs go to a scratch corpus; the committed seeds are only read.
  mkdir -p "$work/$t"
  echo "fuzz: $t for ${seconds} s" >&2
  if ! "$build/fuzz/$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
       -max_len=65536 -print_final_stats=1 -artifact_prefix="$findings/$t-" \
       "$work/$t" "fuzz/corpus/$t" >"$work/$t.log" 2>&1; then
    tail -n 60 "$work/$t.log" >&2
    echo "fuzz: $t FAILED; inputs in $findings/" >&2
    exit 1
  fi
  # `|| true`: a missing stat line must print "?", not end the script under pipefail.
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$work/$t.log" | grep -o '[0-9]*$' || true)
  cov=$(grep -o 'cov: [0-9]*' "$work/$t.log" | tail -1 || true)
  echo "fuzz: $t ok: ${runs:-?} runs, ${cov:-cov: ?} edges, corpus $(ls "$work/$t" | wc -l) new" >&2
done
echo "fuzz: all ${#targets[@]} targets ran ${seconds} s each without a finding" >&2
