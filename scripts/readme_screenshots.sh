#!/usr/bin/env bash
# Regenerate the README's screenshots: a `twin compare` run and a `twin trajectory` run, opened in
# the bundled Rerun viewer headless (needs a Vulkan driver, e.g. Debian's mesa-vulkan-drivers).
set -euo pipefail
cd "$(dirname "$0")/.."
TWIN="${TWIN:-.venv/bin/twin}"
PY="${PY:-.venv/bin/python}"
"$TWIN" compare --out runs/readme-compare
"$TWIN" trajectory --out runs/readme-trajectory
"$PY" scripts/screenshot.py runs/readme-compare/run.rrd docs/img/compare.png --time 1.0
"$PY" scripts/screenshot.py runs/readme-trajectory/run.rrd docs/img/trajectory.png
cp runs/readme-compare/compare.png docs/img/compare_figure8.png
cp runs/readme-trajectory/trajectory.png docs/img/trajectory_figure9.png
