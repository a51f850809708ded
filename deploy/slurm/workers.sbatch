#!/usr/bin/env bash
# The study's workers as one Slurm job array (DESIGN §5, §7): each array task is one long-lived
# `vabs worker` that pulls jobs from the coordinator over ZeroMQ (a Slurm task per job would
# be the bottleneck: ~0.7 tasks/s here). Submitted by submit.sh with --array=0-(N-1) and
# --dependency=after:<coordinator job>, and the environment below.
#
# Threads per worker = SLURM_CPUS_PER_TASK (--cpus-per-task), for the job's own thread pools
# (OPENBLAS_NUM_THREADS stays 1 so the pools do not oversubscribe, DESIGN §8).
#
# Preemption: Slurm sends SIGTERM first (--signal=B:TERM@60 also sends it 60 s before the time
# limit); this script forwards it, the worker sends RELEASE for its lease, and the coordinator
# requeues that job without counting a failure. The task then exits 0.
#
#SBATCH --job-name=vabs-workers
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --signal=B:TERM@60
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail

: "${VABS_BIN:?set by submit.sh: path to the vabs binary on the shared filesystem}"
: "${VABS_RUN_DIR:?set by submit.sh: the run directory on the shared filesystem}"
VABS_ADDR_TIMEOUT_S=${VABS_ADDR_TIMEOUT_S:-600}

task=${SLURM_ARRAY_TASK_ID:-0}
log() { echo "vabs-worker[${SLURM_ARRAY_JOB_ID:-${SLURM_JOB_ID:-local}}_$task]: $*" >&2; }

# The coordinator job writes its address once it runs; wait for it on the shared filesystem.
live_states=PENDING,RUNNING,CONFIGURING,COMPLETING,SUSPENDED,REQUEUED
coordinator_alive() {
  [ -z "${VABS_COORDINATOR_JOB:-}" ] ||
    [ -n "$(squeue -h -j "$VABS_COORDINATOR_JOB" -t "$live_states" -o %i 2>/dev/null)" ]
}
addr_file=$VABS_RUN_DIR/coordinator.addr
gone_s=0
for ((i = 0; i < VABS_ADDR_TIMEOUT_S; i++)); do
  [ -s "$addr_file" ] && break
  [ -f "$VABS_RUN_DIR/study.finished" ] && { log "study already finished"; exit 0; }
  if coordinator_alive; then gone_s=0; else gone_s=$((gone_s + 1)); fi
  [ "$gone_s" -ge 30 ] && { log "coordinator job $VABS_COORDINATOR_JOB ended without an address"; exit 1; }
  sleep 1
done
[ -s "$addr_file" ] || { log "no $addr_file after ${VABS_ADDR_TIMEOUT_S} s; is the coordinator job running?"; exit 1; }
addr=$(head -1 "$addr_file")

threads=${SLURM_CPUS_PER_TASK:-1}
export OPENBLAS_NUM_THREADS=1
export OMP_NUM_THREADS=$threads

# The worker id names the array task, so the jobs table says which task ran what.
args=(--connect "$addr" --threads "$threads"
      --id "slurm-${SLURM_ARRAY_JOB_ID:-$SLURM_JOB_ID}_${SLURM_ARRAY_TASK_ID:-0}")
if [ "${VABS_CURVE:-1}" != 0 ]; then
  args+=(--curve-secret "$VABS_RUN_DIR/keys/worker.secret"
         --server-key "$VABS_RUN_DIR/keys/coordinator.pub")
fi

log "connecting to $addr with $threads threads on $(hostname)"
"$VABS_BIN" worker "${args[@]}" &
child=$!
terminated=0
on_term() {
  terminated=1
  log "SIGTERM (preemption or time limit): handing the job back"
  kill -TERM "$child" 2>/dev/null || true
}
trap on_term TERM INT

# Watchdog: a worker whose coordinator job is gone would reconnect forever; stop it once the
# coordinator job (VABS_COORDINATOR_JOB, set by submit.sh) has been out of the queue for 30 s.
gone_s=0
while kill -0 "$child" 2>/dev/null; do
  sleep 2 &
  wait $! || true
  [ "$terminated" = 0 ] || continue
  if coordinator_alive; then gone_s=0; else gone_s=$((gone_s + 2)); fi
  if [ "$gone_s" -ge 30 ]; then
    log "coordinator job $VABS_COORDINATOR_JOB left the queue 30 s ago: stopping"
    terminated=2
    kill -TERM "$child" 2>/dev/null || true
  fi
done
rc=0
wait "$child" || rc=$?
if [ "$terminated" = 2 ]; then
  [ -f "$VABS_RUN_DIR/study.finished" ] && exit 0
  exit 1
fi
if [ "$terminated" = 1 ]; then
  log "released after SIGTERM (worker exit $rc)"
  exit 0
fi
log "worker exited with $rc"
exit "$rc"
