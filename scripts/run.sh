#!/usr/bin/env bash
# Install softtwin into .venv and run the main job on the built-in twin:
# the paper's open-loop deactuation (its figure 1). Extra arguments go to `twin simulate`.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e .
.venv/bin/twin simulate "$@"
