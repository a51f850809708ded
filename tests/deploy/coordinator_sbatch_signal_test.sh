#!/usr/bin/env bash
# The time-limit / preemption path of deploy/slurm/coordinator.sbatch, run as a plain script
# (no Slurm needed): SIGTERM to the batch shell stops the coordinator with its state committed,
# saves the study file to the run directory and exits 0 without marking the study finished;
# the next run (what the requeued job does) resumes from the saved file and finishes the study
# with nothing run twice and no failure counted. Under Slurm the script also calls
# `scontrol requeue $SLURM_JOB_ID` at that point (not exercised here: SLURM_JOB_ID is unset).
#
# usage: coordinator_sbatch_signal_test.sh VABS_BINARY
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
sbatch_script=$here/../../deploy/slurm/coordinator.sbatch
vabs=${1:?usage: coordinator_sbatch_signal_test.sh VABS_BINARY}
tmp=$(mktemp -d /tmp/vabs_sbatch_signal_XXXXXX)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
  rm -rf "$tmp"
}
trap cleanup EXIT
fail() { echo "FAIL: $*" >&2; tail -n 20 "$tmp"/*.log >&2 2>/dev/null || true; exit 1; }

cat >"$tmp/study.textproto" <<'EOF'
name: "sbatch_signal"
seed: 5
collect { town: "Town01" weathers: [1] control_frames: 100 }
evaluate { town: "Town02" weathers: [10] routes: 2 repetitions: 1 }
densities: [EMPTY, DENSE]
training_seeds: [1, 2, 3]
policy { iterations: 10 batch: 8 }
variant { name: "rgb" rgb {} }
synthetic { kind: SLEEP sleep_ms: 400 }
EOF
export VABS_BIN=$vabs VABS_STUDY=$tmp/study.textproto VABS_RUN_DIR=$tmp/run VABS_CURVE=0
export VABS_DB=$tmp/node/study.db VABS_COORDINATOR_HOST=127.0.0.1
mkdir -p "$VABS_RUN_DIR"

done_jobs() {
  sqlite3 -readonly "$1" "SELECT count(*) FROM jobs WHERE state='done'" 2>/dev/null || echo 0
}
wait_addr() {
  for _ in $(seq 1 300); do
    [ -s "$VABS_RUN_DIR/coordinator.addr" ] && return 0
    sleep 0.1
  done
  fail "the coordinator did not publish its address"
}
start_worker() {
  "$vabs" worker --connect "$(head -1 "$VABS_RUN_DIR/coordinator.addr")" --id "w$1" \
    --heartbeat-ms 200 --reconnect-max-ms 400 --give-up-after 20 >>"$tmp/worker.log" 2>&1 &
  pids+=($!)
}

# 1. Serve, run a few jobs, then SIGTERM the batch shell (Slurm's --signal=B:TERM@60).
bash "$sbatch_script" >>"$tmp/coordinator1.log" 2>&1 &
shell=$!
pids+=("$shell")
wait_addr
start_worker 1
for _ in $(seq 1 300); do
  [ "$(done_jobs "$VABS_DB")" -ge 2 ] && break
  sleep 0.1
done
[ "$(done_jobs "$VABS_DB")" -ge 2 ] || fail "no jobs done before the SIGTERM"
kill -TERM "$shell"
rc=0
wait "$shell" || rc=$?
[ "$rc" = 0 ] || fail "coordinator.sbatch exited $rc after SIGTERM (want 0)"
grep -q "stopped by SIGTERM" "$tmp/coordinator1.log" || fail "no 'stopped by SIGTERM' line"
[ -f "$VABS_RUN_DIR/study.db" ] || fail "the study file was not saved to the run directory"
[ ! -f "$VABS_RUN_DIR/study.finished" ] || fail "a stopped study was marked finished"
saved=$(done_jobs "$VABS_RUN_DIR/study.db")
[ "$saved" -ge 2 ] && [ "$saved" -lt 10 ] || fail "the saved file has $saved jobs done"
echo "ok: SIGTERM saved the study file with $saved of 10 jobs done"

# 2. The requeued run: on a fresh node disk, it resumes from the saved copy. The worker comes
# back under the same id (a Slurm array task keeps its id), which frees its old leases at once.
{ kill -9 "${pids[1]}" && wait "${pids[1]}"; } 2>/dev/null || true
rm -rf "$tmp/node" "$VABS_RUN_DIR/coordinator.addr"
bash "$sbatch_script" >>"$tmp/coordinator2.log" 2>&1 &
shell=$!
pids+=("$shell")
wait_addr
grep -q "resuming from $VABS_RUN_DIR/study.db" "$tmp/coordinator2.log" ||
  fail "the second run did not resume from the saved file"
start_worker 1
rc=0
timeout 60 tail --pid="$shell" -f /dev/null || fail "the resumed study did not finish in 60 s"
wait "$shell" || rc=$?
[ "$rc" = 0 ] || fail "the resumed coordinator.sbatch exited $rc"
[ -f "$VABS_RUN_DIR/study.finished" ] || fail "the resumed study was not marked finished"
[ "$(done_jobs "$VABS_RUN_DIR/study.db")" = 10 ] || fail "not every job is done"
failures=$(sqlite3 -readonly "$VABS_RUN_DIR/study.db" "SELECT sum(failures) FROM jobs")
[ "$failures" = 0 ] || fail "$failures failures counted across the stop"
twice=$(sqlite3 -readonly "$VABS_RUN_DIR/study.db" \
  "SELECT count(*) FROM job_attempts WHERE outcome = 'done' GROUP BY job_id HAVING count(*) > 1" |
  wc -l)
[ "$twice" = 0 ] || fail "$twice jobs have two accepted results"
echo "ok: the resumed run finished the study (10 jobs, no failure, nothing run twice)"
