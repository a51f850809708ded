#!/usr/bin/env bash
# `vabs cost` as a user runs it: Table I of studies/quick.textproto, the paper's rows, --json,
# and exit code 2 with a message naming the file for a missing spec or a bad variant.
# usage: cost_cli_test.sh VABS SOURCE_DIR
set -euo pipefail
vabs=$1
src=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

"$vabs" cost "$src/studies/quick.textproto" >"$tmp/cost.md"
grep -q '^| std6 .*| standard |.*6 |.*400 |.*300 |.*200.0 |$' "$tmp/cost.md" || fail "std6 row: $(cat "$tmp/cost.md")"
grep -q '^| hybrid .*| hybrid .*|.*6 |.*400 |.*20 |.*13.3 |$' "$tmp/cost.md" || fail "hybrid row"
grep -q '^| rgb .*| rgb .*|.*0 |.*0.0 |$' "$tmp/cost.md" || fail "rgb row"
# The paper's five rows: our formula, then the paper's printed hours.
grep -q '| 7466.7 | *7500 |$' "$tmp/cost.md" || fail "paper row 14 x 6400"
grep -q '| 3200.0 | *3200 |$' "$tmp/cost.md" || fail "paper row 6 x 6400"
grep -q '|  *800.0 | *800 |$' "$tmp/cost.md" || fail "paper row 6 x 1600"
grep -q '|  *200.0 | *200 |$' "$tmp/cost.md" || fail "paper row 6 x 400"
grep -q '|  *53.3 | *50 |$' "$tmp/cost.md" || fail "paper row hybrid"

"$vabs" cost "$src/studies/quick.textproto" --json >"$tmp/cost.jsonl"
python3 - "$tmp/cost.jsonl" <<'PY' || fail "json lines"
import json, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
study = {r["variant"]: r for r in rows if r["table"] == "cost"}
paper = [r for r in rows if r["table"] == "cost_paper"]
assert list(study) == ["rgb", "priv6", "std6", "hybrid"], list(study)
assert study["std6"]["hours"] == 200.0 and study["priv6"]["hours"] == 0.0, study
assert [r["paper_hours"] for r in paper] == [7500, 3200, 800, 200, 50], paper
assert all(abs(r["hours"] - r["paper_hours"]) <= 0.07 * r["paper_hours"] for r in paper), paper
PY

set +e
"$vabs" cost "$tmp/missing.textproto" 2>"$tmp/err"; rc=$?
set -e
[ "$rc" = 2 ] || fail "missing spec: exit $rc"
grep -q 'missing.textproto' "$tmp/err" || fail "missing spec: message does not name it"
printf 'name: "bad"\nvariant { name: "std" standard { labelled_images: 5 } }\n' >"$tmp/bad.textproto"
set +e
"$vabs" cost "$tmp/bad.textproto" 2>"$tmp/err"; rc=$?
set -e
[ "$rc" = 2 ] || fail "bad variant: exit $rc"
grep -q 'bad.textproto.*"std"' "$tmp/err" || fail "bad variant: $(cat "$tmp/err")"
echo "cost_cli: ok"
