#!/usr/bin/env bash
# Install softtwin with its test extras into .venv, lint, and run the whole test suite.
# This is the README's test command and exactly what CI (.ci/run) runs.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e ".[test]"
export RERUN_STRICT=1 MPLBACKEND=Agg
.venv/bin/rerun analytics disable >/dev/null 2>&1 || true
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/python -m pytest -q "$@"
