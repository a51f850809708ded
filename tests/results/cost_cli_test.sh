#!/usr/bin/env bash
# `vabs cost` as a user runs it: Table I of a study's variants, the paper's rows, --json, exit
# code 2 with a message naming the file for a missing spec or a bad variant, and every study
# shipped in studies/ prices.
# usage: cost_cli_test.sh VABS SOURCE_DIR
set -euo pipefail
vabs=$1
src=$2
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

cat >"$tmp/study.textproto" <<'SPEC'
name: "costs"
variant { name: "rgb"    rgb {} }
variant { name: "priv6"  privileged { classes: SIX } }
variant { name: "std6"   standard { classes: SIX labelled_images: 400 } }
variant { name: "hybrid" hybrid { labelled_images: 400 label_error_px: 32 } }
SPEC
"$vabs" cost "$tmp/study.textproto" >"$tmp/cost.md"
grep -qE '^\| std6 +\| standard +\| +6 \| +400 \| +300 \| +200\.0 \|$' "$tmp/cost.md" || fail "std6 row"
grep -qE '^\| hybrid +\| hybrid +\| +6 \| +400 \| +20 \| +13\.3 \|$' "$tmp/cost.md" || fail "hybrid row"
grep -qE '^\| rgb +\| rgb +\| +0 \| +0 \| +0 \| +0\.0 \|$' "$tmp/cost.md" || fail "rgb row"
# The paper's five rows: our formula, then the paper's printed hours.
grep -qE '\| +7466\.7 \| +7500 \|$' "$tmp/cost.md" || fail "paper row 14 x 6400"
grep -qE '\| +3200\.0 \| +3200 \|$' "$tmp/cost.md" || fail "paper row 6 x 6400"
grep -qE '\| +800\.0 \| +800 \|$' "$tmp/cost.md" || fail "paper row 6 x 1600"
grep -qE '\| +200\.0 \| +200 \|$' "$tmp/cost.md" || fail "paper row 6 x 400"
grep -qE '\| +53\.3 \| +50 \|$' "$tmp/cost.md" || fail "paper row hybrid"

"$vabs" cost "$tmp/study.textproto" --json >"$tmp/cost.jsonl"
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
for study in "$src"/studies/*.textproto; do
  "$vabs" cost "$study" >/dev/null || fail "vabs cost $study"
done
echo "cost_cli: ok"
