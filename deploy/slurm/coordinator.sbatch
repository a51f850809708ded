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
# Preemption: Slurm sends SIGTERM (--signal=B:TERM@60: 60 s before the time limit, and on
# preemption before the kill); this script forwards it, the coordinator stops serving with its
# state committed, the file is saved, and --requeue brings the job back to resume.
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
VABS_DB=${VABS_DB:-${TMPDIR:-/tmp}/vabs-${SLURM_JOB_ID:-$$}/study.db}
VABS_PORT=${VABS_PORT:-0}

log() { echo "vabs-coordinator[${SLURM_JOB_ID:-local}]: $*" >&2; }

mkdir -p "$(dirname "$VABS_DB")" "$VABS_RUN_DIR/store"
# A requeued job may land on another node: resume from the saved copy.
if [ ! -f "$VABS_DB" ] && [ -f "$VABS_RUN_DIR/study.db" ]; then
  log "resuming from $VABS_RUN_DIR/study.db"
  cp "$VABS_RUN_DIR/study.db" "$VABS_DB"
fi

# Port 0 = pick a free one on this node now (the coordinator binds it a moment later).
if [ "$VABS_PORT" = "0" ]; then
  VABS_PORT=$(python3 -c 'import socket; s=socket.socket(); s.bind(("",0)); print(s.getsockname()[1])')
fi
host=$(hostname -f 2>/dev/null || hostname)
[ -n "${VABS_COORDINATOR_HOST:-}" ] && host=$VABS_COORDINATOR_HOST

args=("$VABS_STUDY" --db "$VABS_DB" --store "$VABS_RUN_DIR/store" --bind "tcp://0.0.0.0:$VABS_PORT")
if [ -f "$VABS_RUN_DIR/keys/coordinator.secret" ]; then
  args+=(--curve-secret "$VABS_RUN_DIR/keys/coordinator.secret"
         --allow-list "$VABS_RUN_DIR/keys/allowed_workers")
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

"$VABS_BIN" coordinator "${args[@]}" &
child=$!
terminated=0
on_term() {
  terminated=1
  log "SIGTERM (preemption or time limit): stopping the coordinator"
  kill -TERM "$child" 2>/dev/null || true
}
trap on_term TERM INT

# Publish the address only once the process runs; written atomically so a worker never reads
# half a line. Workers connect with backoff, so the bind may come a moment later.
echo "tcp://$host:$VABS_PORT" >"$VABS_RUN_DIR/coordinator.addr.tmp"
mv -f "$VABS_RUN_DIR/coordinator.addr.tmp" "$VABS_RUN_DIR/coordinator.addr"
log "serving $VABS_STUDY at tcp://$host:$VABS_PORT (db $VABS_DB)"

rc=0
# `wait` returns early when a trapped signal arrives: wait again for the real exit.
wait "$child" || rc=$?
while kill -0 "$child" 2>/dev/null; do wait "$child" || rc=$?; done
save_db
if [ "$terminated" = 1 ]; then
  log "stopped by SIGTERM; the study resumes when the job is requeued"
  exit 0
fi
[ "$rc" = 0 ] && touch "$VABS_RUN_DIR/study.finished"
log "coordinator exited with $rc"
exit "$rc"
