#!/usr/bin/env bash
# End-to-end test of deploy/slurm on a real one-node Slurm (CTest labels "slurm;e2e"):
# installs slurm-wlm's daemons and munge if missing, starts munged, slurmctld and slurmd with
# state in a temp folder, checks srun and a job array, submits a study through submit.sh,
# waits for it, checks with `vabs status` that every job is done, and stops all it started.
#
# usage: deploy/slurm/test_cluster.sh VABS_BINARY [STUDY]    (exit 77 = skipped: cannot
#        install Slurm here; set VABS_KEEP_TMP=1 to keep the temp folder for a post-mortem)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
vabs=${1:?usage: test_cluster.sh VABS_BINARY [STUDY]}
study=${2:-$here/../../studies/slurm_test.textproto}
vabs=$(cd "$(dirname "$vabs")" && pwd)/$(basename "$vabs")
start_s=$SECONDS

source "$here/local_cluster.sh"
fail() { echo "FAIL: $*" >&2; exit 1; }

vabs_slurm_install || { echo "SKIP: cannot install slurm-wlm/munge here (not root?)"; exit 77; }
tmp=$(mktemp -d /tmp/vabs_slurm_test_XXXXXX)
cleanup() {
  local rc=$?
  vabs_slurm_down
  if [ "$rc" != 0 ] && [ "$rc" != 77 ]; then
    echo "--- logs (kept in $tmp) ---" >&2
    tail -n 30 "$tmp"/slurm/log/*.log "$tmp"/run/logs/* >&2 2>/dev/null || true
  elif [ "${VABS_KEEP_TMP:-0}" != 1 ]; then
    rm -rf "$tmp"
  fi
}
trap cleanup EXIT
vabs_slurm_up "$tmp/slurm" || fail "the one-node cluster did not come up"
echo "cluster up after $((SECONDS - start_s)) s (SLURM_CONF=$SLURM_CONF)"

# 1. srun on the node.
out=$(timeout 60 srun -N1 hostname) || fail "srun -N1 hostname"
[ "$out" = "$(hostname -s)" ] || [ "$out" = "$(hostname)" ] || fail "srun printed '$out'"
echo "ok: srun -N1 hostname -> $out"

# 2. A job array of no-op tasks; every task must complete with exit 0.
array=$(sbatch --parsable --array=0-3 --cpus-per-task=1 -o "$tmp/array-%A_%a.out" \
  --wrap 'echo "task $SLURM_ARRAY_TASK_ID of $SLURM_ARRAY_JOB_ID"')
for i in $(seq 1 120); do
  [ -z "$(squeue -h -j "$array" -o %i)" ] && break
  sleep 0.5
done
[ -z "$(squeue -h -j "$array" -o %i)" ] || fail "array $array still queued after 60 s"
for t in 0 1 2 3; do
  state=$(scontrol -o show job "${array}_$t" | grep -o 'JobState=[A-Z]*' | head -1)
  code=$(scontrol -o show job "${array}_$t" | grep -o ' ExitCode=[0-9:]*' | head -1)
  [ "$state" = "JobState=COMPLETED" ] && [ "$code" = " ExitCode=0:0" ] ||
    fail "array task $t: $state$code"
  grep -q "task $t of $array" "$tmp/array-${array}_$t.out" || fail "array task $t output"
done
echo "ok: job array $array (4 tasks) completed"

# 3. The study through submit.sh, if this vabs has the coordinator and worker built.
if ! "$vabs" coordinator --help >/dev/null 2>&1 || ! "$vabs" worker --help >/dev/null 2>&1 ||
   ! "$vabs" status --help >/dev/null 2>&1; then
  echo "SKIP: study submission: \`vabs coordinator/worker/status --help\` fail in this build" \
       "(the orchestrator is not built yet); cluster bring-up, srun and job array passed"
  exit 0
fi
run=$tmp/run
"$here/submit.sh" "$study" --run-dir "$run" --workers 2 --cpus-per-worker 1 \
  --vabs "$vabs" --wait 240 || fail "submit.sh --wait: the study did not finish"
read -r coordinator_job workers_job < <(. "$run/jobs.env"; echo "$COORDINATOR_JOB $WORKERS_JOB")
for job in "$coordinator_job" "${workers_job}_0" "${workers_job}_1"; do
  line=$(scontrol -o show job "$job")
  [[ "$line" == *JobState=COMPLETED* && "$line" == *" ExitCode=0:0"* ]] ||
    fail "job $job did not complete cleanly: $(grep -o 'JobState=[A-Z]* .*ExitCode=[0-9:]*' <<<"$line" | head -1)"
done
status=$("$vabs" status "$run/study.db" --json) || fail "vabs status $run/study.db --json"
python3 - "$status" <<'PY' || fail "vabs status: not every job is done"
import json, sys
lines = [l for l in sys.argv[1].splitlines() if l.strip().startswith("{")]
doc = json.loads(lines[-1])
jobs = doc.get("jobs", doc)
done, total = jobs.get("done", -1), jobs.get("total")
if total is None:
    total = sum(jobs.get(k, 0) for k in ("pending", "running", "done", "failed"))
print(f"vabs status: {done}/{total} jobs done, failed {jobs.get('failed', 0)}")
sys.exit(0 if total > 0 and done == total else 1)
PY
if "$vabs" report --help >/dev/null 2>&1; then
  "$vabs" report "$run/study.db" >"$tmp/report.md" || fail "vabs report $run/study.db"
  [ -s "$tmp/report.md" ] || fail "vabs report printed nothing"
  echo "ok: vabs report ($(wc -l <"$tmp/report.md") lines)"
fi
echo "ok: study $(basename "$study") finished on Slurm in $((SECONDS - start_s)) s total"
