#!/usr/bin/env python3
"""Fails, naming the tests, unless every CTest test carries exactly one of the labels unit, e2e
and slow (docs/testing.md). usage: check_labels.py CTEST BUILD_DIR"""
import json
import subprocess
import sys

KINDS = {"unit", "e2e", "slow"}


def main():
    ctest, build_dir = sys.argv[1], sys.argv[2]
    out = subprocess.run([ctest, "--show-only=json-v1"], cwd=build_dir, capture_output=True,
                         text=True, check=True)
    tests = json.loads(out.stdout)["tests"]
    bad = []
    for t in tests:
        labels = set()
        for p in t.get("properties", []):
            if p["name"] == "LABELS":
                labels.update(p["value"])
        kinds = sorted(labels & KINDS)
        if len(kinds) != 1:
            bad.append(f"{t['name']}: {kinds or 'none'} (labels {sorted(labels)})")
    if not tests:
        bad.append(f"no tests listed by {ctest} in {build_dir}")
    for b in bad:
        print(f"test without exactly one of unit, e2e, slow: {b}", file=sys.stderr)
    print(f"{len(tests)} tests, {len(bad)} mislabelled")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
