#!/usr/bin/env bash
# End-to-end test of deploy/slurm on a real one-node Slurm (CTest labels "slurm;e2e"):
# installs slurm-wlm's daemons and munge if missing, starts munged, slurmctld and slurmd with
# state in a temp folder, checks srun and a job array, submits a study through submit.sh,
# waits for it, checks with `vabs status` that every job is done, and stops all it started.
#
# Every wait is bounded so the whole test stays under CTest's 300 s even when it fails (it
# takes ~45 s here, plus ~15 s for apt-get the first time).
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

# slurmd runs jobs as their users, so a test cluster needs root; elsewhere this is skipped.
[ "$(id -u)" = 0 ] || { echo "SKIP: a one-node Slurm needs root (slurmd); run as root"; exit 77; }
vabs_slurm_install || { echo "SKIP: cannot install slurm-wlm/munge here (no apt?)"; exit 77; }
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
for i in $(seq 1 60); do
  [ -z "$(squeue -h -j "$array" -o %i)" ] && break
  sleep 0.5
done
[ -z "$(squeue -h -j "$array" -o %i)" ] || fail "array $array still queued after 30 s"
for t in 0 1 2 3; do
  state=$(scontrol -o show job "${array}_$t" | grep -o 'JobState=[A-Z]*' | head -1)
  code=$(scontrol -o show job "${array}_$t" | grep -o ' ExitCode=[0-9:]*' | head -1)
  [ "$state" = "JobState=COMPLETED" ] && [ "$code" = " ExitCode=0:0" ] ||
    fail "array task $t: $state$code"
  grep -q "task $t of $array" "$tmp/array-${array}_$t.out" || fail "array task $t output"
done
echo "ok: job array $array (4 tasks) completed"

# 3. The study through submit.sh (a vabs without a working coordinator or worker fails here).
if ! "$vabs" coordinator --help >/dev/null 2>&1 || ! "$vabs" worker --help >/dev/null 2>&1 ||
   ! "$vabs" status --help >/dev/null 2>&1; then
  echo "FAIL: \`vabs coordinator/worker/status --help\` fail in this build ($vabs);" \
       "cluster bring-up, srun and job array passed, the study submission cannot run" >&2
  exit 1
fi
run=$tmp/run
# The coordinator's "local disk" default ($TMPDIR/vabs-$USER/...) inside the temp folder.
mkdir -p "$tmp/node-tmp"
TMPDIR=$tmp/node-tmp "$here/submit.sh" "$study" --run-dir "$run" --workers 2 --cpus-per-worker 1 \
  --vabs "$vabs" --wait 90 || fail "submit.sh --wait: the study did not finish"
read -r coordinator_job workers_job < <(. "$run/jobs.env"; echo "$COORDINATOR_JOB $WORKERS_JOB")
for job in "$coordinator_job" "${workers_job}_0" "${workers_job}_1"; do
  line=$(scontrol -o show job "$job")
  [[ "$line" == *JobState=COMPLETED* && "$line" == *" ExitCode=0:0"* ]] ||
    fail "job $job did not complete cleanly: $(grep -o 'JobState=[A-Z]* .*ExitCode=[0-9:]*' <<<"$line" | head -1)"
done
# It ran over CURVE: submit.sh wrote the keys, both sides say so, nobody was refused.
[ -f "$run/keys/coordinator.secret" ] && [ -f "$run/keys/allowed_workers" ] ||
  fail "submit.sh wrote no CURVE keys in $run/keys"
grep -q "CURVE on: server key" "$run"/logs/coordinator-*.out ||
  fail "the coordinator did not run with CURVE (see $run/logs)"
[ "$(grep -l "CURVE on: worker key" "$run"/logs/worker-*.out | wc -l)" -ge 2 ] ||
  fail "the workers did not run with CURVE (see $run/logs)"
! grep -q "not on the allow-list" "$run"/logs/coordinator-*.out ||
  fail "the coordinator refused a worker of this study (see $run/logs)"
echo "ok: the study ran over CURVE (keys in $run/keys)"
status=$("$vabs" status "$run/study.db" --json) || fail "vabs status $run/study.db --json"
python3 - "$status" <<'PY' || fail "vabs status: not every job is done: $status"
import json, sys
lines = [l for l in sys.argv[1].splitlines() if l.strip().startswith("{")]
doc = json.loads(lines[-1])
studies = doc.get("studies", [doc])
ok = bool(studies)
for s in studies:
    jobs = s.get("jobs", {})
    print(f"vabs status: study {s.get('name')}: {jobs.get('done')}/{jobs.get('total')} jobs "
          f"done, {jobs.get('failed')} failed, finished={s.get('finished')}")
    ok &= jobs.get("total", 0) > 0 and jobs.get("done") == jobs.get("total") and \
        jobs.get("failed") == 0 and s.get("finished") is True
sys.exit(0 if ok else 1)
PY
# The report: the same study run by `vabs local` on this machine must give the same tables.
if "$vabs" report --help >/dev/null 2>&1; then
  "$vabs" report "$run/study.db" >"$tmp/report.md" || fail "vabs report $run/study.db"
  grep -q "^# Study $(grep -o '^name: "[^"]*"' "$study" | cut -d'"' -f2)" "$tmp/report.md" ||
    fail "the report does not name the study"
  (cd "$tmp" && "$vabs" local "$study" --workers 2 --db "$tmp/local.db" >/dev/null 2>&1) ||
    fail "vabs local $study"
  "$vabs" report "$tmp/local.db" >"$tmp/local_report.md" || fail "vabs report $tmp/local.db"
  # Every table but the schedule, which holds the measured wall times of two different runs.
  for f in report local_report; do
    sed '/^## Schedule:/,$d' "$tmp/$f.md" >"$tmp/$f.tables.md"
  done
  grep -q '^## Table II' "$tmp/report.tables.md" || fail "the report has no Table II"
  diff -u "$tmp/local_report.tables.md" "$tmp/report.tables.md" >&2 ||
    fail "the Slurm run's report differs from the local run's"
  echo "ok: vabs report ($(wc -l <"$tmp/report.md") lines) equals the local run's"
fi
echo "ok: study $(basename "$study") finished on Slurm after $((SECONDS - start_s)) s"

# 4. Preemption: SIGTERM to a busy worker's batch shell (what Slurm sends before a preemption
# kill) hands its job back; the study still finishes with no failure counted.
preempt=$tmp/preempt.textproto
sed -e 's/^name: .*/name: "slurm_preempt"/' -e 's/sleep_ms: [0-9]*/sleep_ms: 1500/' "$study" >"$preempt"
run2=$tmp/run_preempt
"$here/submit.sh" "$preempt" --run-dir "$run2" --workers 2 --cpus-per-worker 1 \
  --vabs "$vabs" --db "$tmp/preempt_live.db" >/dev/null || fail "submit.sh (preemption run)"
read -r coordinator_job workers_job < <(. "$run2/jobs.env"; echo "$COORDINATOR_JOB $WORKERS_JOB")
# Jobs leased to array task 0 (its worker id is slurm-<array job>_0, see workers.sbatch). Wait
# until task 0 itself holds a job: counting all running jobs raced with task 1 taking two leases
# (running + prefetched) before task 0 had connected.
task0_jobs() {
  sqlite3 -readonly "$tmp/preempt_live.db" \
    "SELECT count(*) FROM jobs WHERE state='running' AND worker='slurm-${workers_job}_0'" \
    2>/dev/null || echo 0
}
for i in $(seq 1 60); do
  [ "$(task0_jobs)" -ge 1 ] && break
  sleep 0.5
done
[ "$(task0_jobs)" -ge 1 ] || fail "array task 0 never held a job of the preemption study"
sleep 0.5  # the ASSIGN is committed before it is sent: give it time to reach the worker
scancel --batch --signal=TERM "${workers_job}_0" || fail "scancel --signal=TERM ${workers_job}_0"
live_states=PENDING,RUNNING,CONFIGURING,COMPLETING,SUSPENDED,REQUEUED
for i in $(seq 1 120); do
  [ -z "$(squeue -h -j "$coordinator_job,$workers_job" -t "$live_states" -o %i)" ] && break
  sleep 0.5
done
[ -n "$(ls "$tmp"/node-tmp/vabs-*/*/study.db 2>/dev/null)" ] ||
  fail "the coordinator's live study file is not under \$TMPDIR/vabs-\$USER/"
[ -f "$run2/study.finished" ] || fail "the study did not finish after the preemption"
grep -q "handing the job back" "$run2/logs/worker-${workers_job}_0.out" ||
  fail "worker 0 did not see the SIGTERM"
grep -q "released by" "$run2"/logs/coordinator-*.out || fail "the coordinator saw no RELEASE"
line=$(scontrol -o show job "${workers_job}_0")
[[ "$line" == *JobState=COMPLETED* && "$line" == *" ExitCode=0:0"* ]] ||
  fail "the preempted array task did not end cleanly"
"$vabs" status "$run2/study.db" --json | python3 -c '
import json, sys
s = json.loads(sys.stdin.read())["studies"][0]
j = s["jobs"]
print("vabs status: study %s: %d/%d done, %d failed, %d failed attempts, %d attempts"
      % (s["name"], j["done"], j["total"], j["failed"], len(s["failures"]), j["attempts"]))
sys.exit(0 if j["done"] == j["total"] and j["failed"] == 0 and not s["failures"] else 1)' ||
  fail "the preempted job was counted as a failure"
echo "ok: SIGTERM to a busy worker released its job; study finished, no failure counted"
echo "ok: all Slurm checks passed in $((SECONDS - start_s)) s"
