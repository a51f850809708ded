#!/usr/bin/env bash
# The study's coordinator as one Slurm job (DESIGN §5, §7). Submitted by submit.sh, which sets
# the environment below; the workers are a separate job array (workers.sbatch).
#
# Where things live (DESIGN §2, §5):
#   VABS_RUN_DIR (shared filesystem)  the artifact store ($VABS_RUN_DIR/store), the keys, the
#                                     address file workers read, and a copy of the study file
#   VABS_DB (coordinator's local disk) the live SQLite file (WAL wants a local disk); copied to
#                                     $VABS_RUN_DIR/study.db when the coordinator stops, and
#                                     copied back from there when a requeued job starts fresh
#
# Preemption and the time limit: Slurm sends SIGTERM (--signal=B:TERM@60: 60 s before the time
# limit, and on preemption before the kill); this script forwards it, the coordinator stops
# serving with its state committed, the file is saved, and the job requeues itself (Slurm's
# --requeue covers preemption and node failure, not the time limit) to resume from the file.
#
#SBATCH --job-name=vabs-coordinator
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --signal=B:TERM@60
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail

: "${VABS_BIN:?set by submit.sh: path to the vabs binary on the shared filesystem}"
: "${VABS_STUDY:?set by submit.sh: the study spec (.textproto)}"
: "${VABS_RUN_DIR:?set by submit.sh: the run directory on the shared filesystem}"
# Keyed by the run directory: a requeue on the same node finds its file again.
run_key=$(printf '%s' "$VABS_RUN_DIR" | sha1sum | cut -c1-12)
VABS_DB=${VABS_DB:-${TMPDIR:-/tmp}/vabs-$(id -un)/$run_key/study.db}
VABS_PORT=${VABS_PORT:-0}

log() { echo "vabs-coordinator[${SLURM_JOB_ID:-local}]: $*" >&2; }

mkdir -p "$(dirname "$VABS_DB")" "$VABS_RUN_DIR/store"
# A requeued job may land on another node, or on this one after a run elsewhere: resume from
# the saved copy when this node has none or an older one.
if [ -f "$VABS_RUN_DIR/study.db" ] && { [ ! -f "$VABS_DB" ] || [ "$VABS_RUN_DIR/study.db" -nt "$VABS_DB" ]; }; then
  log "resuming from $VABS_RUN_DIR/study.db"
  rm -f "$VABS_DB-wal" "$VABS_DB-shm"
  cp "$VABS_RUN_DIR/study.db" "$VABS_DB"
fi

host=$(hostname -f 2>/dev/null || hostname)
[ -n "${VABS_COORDINATOR_HOST:-}" ] && host=$VABS_COORDINATOR_HOST
# Port 0 = let the coordinator bind any free port and report it through --endpoint-file.
bind_port=$VABS_PORT
[ "$VABS_PORT" = "0" ] && bind_port='*'
endpoint_file=$(dirname "$VABS_DB")/endpoint
rm -f "$endpoint_file"

args=("$VABS_STUDY" --db "$VABS_DB" --store "$VABS_RUN_DIR/store"
      --bind "tcp://0.0.0.0:$bind_port" --endpoint-file "$endpoint_file")
# CURVE unless submit.sh --no-curve (VABS_CURVE=0): the coordinator refuses a non-loopback
# bind without it unless told --insecure.
if [ "${VABS_CURVE:-1}" = 0 ]; then
  args+=(--insecure)
elif [ -f "$VABS_RUN_DIR/keys/coordinator.secret" ]; then
  args+=(--curve-secret "$VABS_RUN_DIR/keys/coordinator.secret"
         --allow-list "$VABS_RUN_DIR/keys/allowed_workers")
else
  log "no $VABS_RUN_DIR/keys/coordinator.secret: run submit.sh (it writes the keys) or --no-curve"
  exit 1
fi

save_db() {
  [ -f "$VABS_DB" ] || return 0
  # A consistent copy even if a reader has the file open; plain cp when sqlite3 is missing.
  if ! command -v sqlite3 >/dev/null ||
     ! sqlite3 "$VABS_DB" ".backup '$VABS_RUN_DIR/study.db.tmp'"; then
    log "no sqlite3 .backup: copying the file as it is"
    cp "$VABS_DB" "$VABS_RUN_DIR/study.db.tmp"
  fi
  mv -f "$VABS_RUN_DIR/study.db.tmp" "$VABS_RUN_DIR/study.db"
  log "saved the study file to $VABS_RUN_DIR/study.db"
}

# vabs-coordinator (built beside vabs) is the same command without libtorch and OpenCV in the
# process: about 150 MB less resident memory on the coordinator's node.
coordinator=("$VABS_BIN" coordinator)
if [ -x "$(dirname "$VABS_BIN")/vabs-coordinator" ]; then
  coordinator=("$(dirname "$VABS_BIN")/vabs-coordinator")
fi
"${coordinator[@]}" "${args[@]}" &
child=$!
terminated=0
on_term() {
  terminated=1
  log "SIGTERM (preemption or time limit): stopping the coordinator"
  kill -TERM "$child" 2>/dev/null || true
}
trap on_term TERM INT

# Publish the address once the coordinator has bound (it writes the endpoint file then),
# atomically, so a worker never reads half a line.
for ((i = 0; i < 1200; i++)); do
  [ -s "$endpoint_file" ] && break
  kill -0 "$child" 2>/dev/null || break
  sleep 0.1
done
if [ -s "$endpoint_file" ]; then
  endpoint=$(head -1 "$endpoint_file")
  echo "tcp://$host:${endpoint##*:}" >"$VABS_RUN_DIR/coordinator.addr.tmp"
  mv -f "$VABS_RUN_DIR/coordinator.addr.tmp" "$VABS_RUN_DIR/coordinator.addr"
  log "serving $VABS_STUDY at tcp://$host:${endpoint##*:} (bound $endpoint, db $VABS_DB)"
else
  log "the coordinator did not report its endpoint; see the lines above"
fi

rc=0
# `wait` returns early when a trapped signal arrives: wait again for the real exit.
wait "$child" || rc=$?
while kill -0 "$child" 2>/dev/null; do wait "$child" || rc=$?; done
save_db
[ "$rc" = 0 ] && touch "$VABS_RUN_DIR/study.finished"
if [ "$terminated" = 1 ]; then
  if [ -n "${SLURM_JOB_ID:-}" ] && [ "${VABS_REQUEUE:-1}" != 0 ] && [ "$rc" != 0 ]; then
    # rc 0 would mean the study ended just then: nothing to resume.
    if scontrol requeue "$SLURM_JOB_ID"; then
      log "requeued job $SLURM_JOB_ID: the study resumes from the saved file"
    else
      log "scontrol requeue $SLURM_JOB_ID failed: resubmit coordinator.sbatch to resume"
    fi
  else
    log "stopped by SIGTERM; run coordinator.sbatch again to resume"
  fi
  exit 0
fi
log "coordinator exited with $rc"
exit "$rc"
