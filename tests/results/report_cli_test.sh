#!/usr/bin/env bash
# `vabs report` and `vabs export` as a user runs them: formats, --json, --html, exit codes, and
# the upgrade of an older study file.
# usage: report_cli_test.sh VABS FIXTURE_TOOL
set -euo pipefail
vabs=$1
fixture=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

"$fixture" "$tmp/study.db"
"$vabs" report "$tmp/study.db" >"$tmp/report.md"
grep -q '^| E    |     26 |     44 |     42 |     48 |     46 | 41.20 | 8.79 | 0.21 | ±10.91 |       62 % | 5/5 seeds |$' "$tmp/report.md" \
  || fail "markdown Table II row for CILRS E"
grep -q '2/3 seeds (1 failed)' "$tmp/report.md" || fail "missing seeds not reported"
# (Output to files, not pipes: with pipefail an early-exiting grep -q would fail the pipe.)
"$vabs" report "$tmp/study.db" --format latex >"$tmp/report.tex"
grep -qF '41.20 & 8.79 & 0.21 & $\pm$10.91' "$tmp/report.tex" || fail "latex"
"$vabs" report "$tmp/study.db" --format csv >"$tmp/report.csv"
grep -q '^table2,E,26,44,42,48,46,41.20,8.79,0.21' "$tmp/report.csv" || fail "csv"
"$vabs" report "$tmp/study.db" --json >"$tmp/report.jsonl"
python3 - "$tmp/report.jsonl" <<'PY' || fail "json lines"
import json, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
cell = [r for r in rows if r["table"] == "table2" and r["variant"] == "hybrid" and r["density"] == "regular"]
assert len(cell) == 1 and abs(cell[0]["std"] - 3.5777087639996634) < 1e-12, cell
PY
"$vabs" report "$tmp/study.db" --html "$tmp/report.html" >/dev/null
grep -q '<svg class="stacked-bars"' "$tmp/report.html" || fail "html page without bars"

# --compare: one comparison, every format, and a clear error for an unknown variant.
"$vabs" report "$tmp/study.db" --compare hybrid cilrs >"$tmp/compare.md"
grep -qF '| Town02 | test weather | D    |       24.80 |       5.60 | 19.20 | [9.39, 29.01]  |      7.9 |' \
  "$tmp/compare.md" || fail "compare markdown: $(cat "$tmp/compare.md")"
grep -q 'Table II' "$tmp/compare.md" && fail "compare prints only the comparison"
"$vabs" report "$tmp/study.db" --compare hybrid cilrs --json >"$tmp/compare.jsonl"
python3 - "$tmp/compare.jsonl" <<'PY' || fail "compare json"
import json, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
assert {r["table"] for r in rows} == {"comparison"} and len(rows) == 4, rows
dense = [r for r in rows if r["density"] == "dense"][0]
assert abs(dense["p_improvement"] - 0.98) < 1e-12 and dense["seeds_needed_per_side"] == 3, dense
PY
"$vabs" report "$tmp/study.db" --compare hybrid cilrs --format latex >"$tmp/compare.tex"
grep -qF '19.20 & [9.39, 29.01]' "$tmp/compare.tex" || fail "compare latex"
set +e
"$vabs" report "$tmp/study.db" --compare hybird cilrs >/dev/null 2>"$tmp/err"; rc=$?
set -e
[ "$rc" = 2 ] || fail "unknown variant: exit $rc"
grep -q 'its variants are: cilrs, hybrid, std6' "$tmp/err" || fail "unknown variant: $(cat "$tmp/err")"

# vabs export: tidy rows with a header, as csv.reader / pandas read them; --json the same rows.
"$vabs" export "$tmp/study.db" --episodes >"$tmp/episodes.csv"
"$vabs" export "$tmp/study.db" --seeds --json >"$tmp/seeds.jsonl"
python3 - "$tmp/episodes.csv" "$tmp/seeds.jsonl" <<'PY' || fail "export"
import csv, json, sys
rows = list(csv.DictReader(open(sys.argv[1])))
cilrs = [r for r in rows if r["variant"] == "cilrs" and r["training_seed"] == "1" and r["density"] == "empty"]
assert len(cilrs) == 50 and sum(r["outcome"] == "success" for r in cilrs) == 13, len(cilrs)
assert all(r["study"] == "fixture" and int(r["episode_seed"]) >= 0 for r in rows), rows[0]
seeds = [json.loads(line) for line in open(sys.argv[2])]
cell = [r for r in seeds if r["variant"] == "cilrs" and r["training_seed"] == 1 and r["density"] == "empty"]
assert len(cell) == 1 and cell[0]["success"] == 26.0 and cell[0]["episodes"] == 50, cell
PY
set +e
"$vabs" export "$tmp/study.db" 2>"$tmp/err"; rc=$?
set -e
[ "$rc" = 2 ] || fail "export without a choice: exit $rc"
grep -q -- '--episodes or --seeds' "$tmp/err" || fail "export: $(cat "$tmp/err")"

# Errors: exit code 2 and a message naming the file.
set +e
"$vabs" report "$tmp/missing.db" 2>"$tmp/err"; rc=$?
set -e
[ "$rc" = 2 ] || fail "missing file: exit $rc"
grep -q 'missing.db' "$tmp/err" || fail "missing file: message does not name it"

# A schema-1 file: refused with the upgrade command, then upgraded by it.
sqlite3 "$tmp/study.db" "DELETE FROM schema_version WHERE version > 1; DROP TABLE seed_decisions;
  DROP VIEW seed_stats; DROP VIEW repetition_stats; DROP VIEW seed_counts;
  DROP VIEW seed_rates_all; DROP VIEW seed_rates_overall; DROP VIEW planned_cells;
  DROP VIEW seed_rates; DROP VIEW run_rates; DROP TABLE densities; DROP TABLE t_quantiles;
  ALTER TABLE episodes DROP COLUMN hit_while_stopped; DROP TABLE job_progress;
  ALTER TABLE job_attempts DROP COLUMN run_started_at; ALTER TABLE job_attempts DROP COLUMN wall_s;
  ALTER TABLE jobs DROP COLUMN run_started_at;"
set +e
"$vabs" report "$tmp/study.db" >/dev/null 2>"$tmp/err"; rc=$?
set -e
[ "$rc" = 2 ] || fail "old file: exit $rc"
grep -q 'vabs report --upgrade' "$tmp/err" || fail "old file: no upgrade hint: $(cat "$tmp/err")"
"$vabs" report --upgrade "$tmp/study.db" >"$tmp/upgraded.md"
grep -q '41.20' "$tmp/upgraded.md" || fail "upgrade"
echo "report CLI test passed"
