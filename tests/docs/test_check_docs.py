#!/usr/bin/env python3
"""scripts/check_docs.py finds each kind of stale reference (the BAD lines of stale.md, one
finding each) and nothing on the OK lines.

    test_check_docs.py ROOT CLI
"""
import os
import subprocess
import sys

root, cli = sys.argv[1], sys.argv[2]
fixture = os.path.join(root, "tests", "docs", "stale.md")
r = subprocess.run([sys.executable, os.path.join(root, "scripts", "check_docs.py"), "--root", root, "--cli", cli,
                    "tests/docs/stale.md"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
lines = open(fixture, encoding="utf-8").read().splitlines()
found = {}
for f in r.stdout.splitlines():
    if f.startswith("tests/docs/stale.md:"):
        n = int(f.split(":")[1])
        found.setdefault(n, []).append(f)
failures = []
for n, line in enumerate(lines, 1):
    if line.startswith("BAD:") and n not in found:
        failures.append(f"line {n} not reported: {line}")
    if line.startswith("OK:") and n in found:
        failures.append(f"line {n} reported: {found[n]}")
continued = next(n for n, l in enumerate(lines, 1) if l.startswith("codetalker predict --config c.yaml"))
if not any("--bogus-continued-flag" in f for f in found.get(continued, [])):
    failures.append("the flag on a continued command line was not reported")
if r.returncode != 1:
    failures.append(f"exit status {r.returncode}, expected 1")
print(r.stdout)

# Sources: the comments' citations (stale_source.h, the same BAD/OK convention).
src = "tests/docs/stale_source.h"
rs = subprocess.run([sys.executable, os.path.join(root, "scripts", "check_docs.py"), "--root", root, "--source", src,
                     "tests/docs/empty.md"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
reported = {int(f.split(":")[1]) for f in rs.stdout.splitlines() if f.startswith(src + ":")}
for n, line in enumerate(open(os.path.join(root, src), encoding="utf-8").read().splitlines(), 1):
    if "BAD:" in line and n not in reported:
        failures.append(f"{src} line {n} not reported: {line}")
    if "OK:" in line and n in reported:
        failures.append(f"{src} line {n} reported: {line}")
if rs.returncode != 1:
    failures.append(f"sources: exit status {rs.returncode}, expected 1")
print(rs.stdout)
for f in failures:
    print("FAIL:", f)
sys.exit(1 if failures else 0)
