#!/usr/bin/env bash
# The test command: bootstrap the venv if needed, lint + format check, plugin discovery check, pytest.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/bootstrap.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/ruff check .
.venv/bin/ruff format --check .
# The example third-party adapter and task must be discovered through their installed entry points.
.venv/bin/fp2 plugins --json | .venv/bin/python -c "import json,sys; d=json.load(sys.stdin); \
names=[b['name'] for b in d['backend']]; assert 'example_vla' in names, names; print('fp2 plugins:', names); \
tasks=[t['name'] for t in d['task']]; assert 'press_table' in tasks, tasks; print('fp2 plugins:', tasks)"
# The counts are also printed from the JUnit report, so the closing line survives whatever a test does
# to the terminal (it went missing in two full runs with extra pytest options); the exit code is pytest's.
REPORT="$ROOT/.pytest-report.xml"
set +e
.venv/bin/python -m pytest tests examples/fp2-example-adapter/tests examples/fp2-example-task/tests -q --junitxml="$REPORT" "$@"
rc=$?
set -e
.venv/bin/python - "$REPORT" <<'PY' || true
import sys
import xml.etree.ElementTree as ET

suites = ET.parse(sys.argv[1]).getroot()
suites = [suites] if suites.tag == "testsuite" else list(suites)
n = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
failed = n["failures"] + n["errors"]
print(f"pytest: {n['tests'] - failed - n['skipped']} passed, {failed} failed, {n['skipped']} skipped")
PY
exit $rc
