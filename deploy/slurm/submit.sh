#!/usr/bin/env bash
# Submits a study to Slurm: the coordinator as one job, the workers as a job array that starts
# once the coordinator runs (--dependency=after:). See deploy/slurm/README.md.
#
# usage: deploy/slurm/submit.sh STUDY.textproto --run-dir DIR [options] [-- sbatch args...]
#   --run-dir DIR         run directory on the shared filesystem (store, keys, logs, study.db)
#   --workers N           array tasks, one long-lived worker each (default 4)
#   --cpus-per-worker C   --cpus-per-task of each worker = its --threads (default 2)
#   --vabs PATH           the vabs binary, on the shared filesystem (default: next to this repo)
#   --db PATH             the live SQLite file on the coordinator's local disk
#                         (default $TMPDIR/vabs-<job>/study.db, saved to DIR/study.db at exit)
#   --port P              coordinator port (default 0: a free one on its node)
#   --partition P, --time T, --account A   passed to both sbatch calls
#   --no-curve            plain TCP, no CURVE keys (only on a network you trust)
#   --wait SECONDS        wait for both jobs to leave the queue; exit 0 iff the study finished
# Everything after `--` goes to both sbatch calls.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
usage() { sed -n '/^# usage:/,/^[^#]/p' "$0" | grep '^#' | sed 's/^# \{0,1\}//' >&2; exit 2; }
die() { echo "submit.sh: $*" >&2; exit 2; }

study="" run_dir="" workers=4 cpus=2 vabs="" db="" port=0 curve=1 wait_s=""
common=()
while [ $# -gt 0 ]; do
  case "$1" in
    --run-dir) run_dir=$2; shift 2 ;;
    --workers) workers=$2; shift 2 ;;
    --cpus-per-worker) cpus=$2; shift 2 ;;
    --vabs) vabs=$2; shift 2 ;;
    --db) db=$2; shift 2 ;;
    --port) port=$2; shift 2 ;;
    --partition|--time|--account) common+=("$1=$2"); shift 2 ;;
    --no-curve) curve=0; shift ;;
    --wait) wait_s=$2; shift 2 ;;
    -h|--help) usage ;;
    --) shift; common+=("$@"); break ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) [ -z "$study" ] || die "one study only (got $study and $1)"; study=$1; shift ;;
  esac
done
[ -n "$study" ] || usage
[ -n "$run_dir" ] || die "--run-dir DIR is required: a directory on the shared filesystem"
[ -f "$study" ] || die "study spec $study not found"
[[ "$workers" =~ ^[1-9][0-9]*$ ]] || die "--workers must be a positive integer, got $workers"
[[ "$cpus" =~ ^[1-9][0-9]*$ ]] || die "--cpus-per-worker must be a positive integer, got $cpus"
[[ "$port" =~ ^[0-9]+$ ]] || die "--port must be a number, got $port"
if [ -z "$vabs" ]; then
  for candidate in "$here/../../build/vabs" "$(command -v vabs || true)"; do
    [ -n "$candidate" ] && [ -x "$candidate" ] && { vabs=$candidate; break; }
  done
fi
[ -n "$vabs" ] && [ -x "$vabs" ] || die "no vabs binary: build it (deploy/build.sh) or pass --vabs PATH"
command -v sbatch >/dev/null || die "sbatch not found: run this on a Slurm login node"

mkdir -p "$run_dir/logs"
run_dir=$(cd "$run_dir" && pwd)
vabs=$(cd "$(dirname "$vabs")" && pwd)/$(basename "$vabs")

# The coordinator reads the study from the run directory; a resumed run must bring the same
# text (the study file refuses another), so an existing copy is kept and compared.
if [ -f "$run_dir/study.textproto" ]; then
  cmp -s "$study" "$run_dir/study.textproto" ||
    die "$run_dir already holds another study spec; use a new --run-dir"
else
  cp "$study" "$run_dir/study.textproto"
fi

# CURVE (docs/design.md): one server key pair, one worker key pair shared by the array tasks, and
# the allow-list holding the worker key. The sbatch scripts pass them when the files exist.
if [ "$curve" = 1 ] && [ ! -f "$run_dir/keys/coordinator.secret" ]; then
  "$vabs" coordinator --help 2>/dev/null | grep -q -- "--curve-secret" ||
    die "this vabs has no CURVE flags (--curve-secret); rebuild it, or pass --no-curve"
  "$vabs" keygen --out "$run_dir/keys" --name coordinator >/dev/null
  "$vabs" keygen --out "$run_dir/keys" --name worker \
    --allow-list "$run_dir/keys/allowed_workers" >/dev/null
  echo "submit.sh: CURVE keys in $run_dir/keys" >&2
fi
[ "$curve" = 1 ] || echo "submit.sh: WARNING: --no-curve: plain TCP, any host can take jobs" >&2

export VABS_BIN=$vabs VABS_STUDY=$run_dir/study.textproto VABS_RUN_DIR=$run_dir VABS_PORT=$port VABS_CURVE=$curve
[ -n "$db" ] && export VABS_DB=$db
rm -f "$run_dir/coordinator.addr" "$run_dir/study.finished"

coordinator_job=$(sbatch --parsable "${common[@]}" \
  --output="$run_dir/logs/coordinator-%j.out" "$here/coordinator.sbatch")
coordinator_job=${coordinator_job%%;*}
export VABS_COORDINATOR_JOB=$coordinator_job
workers_job=$(sbatch --parsable "${common[@]}" \
  --array="0-$((workers - 1))" --cpus-per-task="$cpus" \
  --dependency="after:$coordinator_job" \
  --output="$run_dir/logs/worker-%A_%a.out" "$here/workers.sbatch")
workers_job=${workers_job%%;*}
printf 'COORDINATOR_JOB=%s\nWORKERS_JOB=%s\n' "$coordinator_job" "$workers_job" \
  >"$run_dir/jobs.env"
echo "submit.sh: coordinator job $coordinator_job, workers job array $workers_job" \
     "(0-$((workers - 1)), $cpus CPUs each); logs in $run_dir/logs" >&2
echo "$coordinator_job $workers_job"

[ -n "$wait_s" ] || exit 0
live_states=PENDING,RUNNING,CONFIGURING,COMPLETING,SUSPENDED,REQUEUED
queued() { squeue -h -j "$coordinator_job,$workers_job" -t "$live_states" -o %i 2>/dev/null; }
for ((i = 0; i < wait_s; i++)); do
  [ -z "$(queued)" ] && break
  sleep 1
done
if [ -n "$(queued)" ]; then
  echo "submit.sh: jobs still queued or running after $wait_s s" >&2
  exit 1
fi
[ -f "$run_dir/study.finished" ] || { echo "submit.sh: the study did not finish; see $run_dir/logs" >&2; exit 1; }
echo "submit.sh: study finished; results in $run_dir/study.db" >&2
