#!/usr/bin/env bash
# Issue 21's table through the firmware: `twin rehearse` (compare through `twin emulate
# --firmware` beside the board-actuated twin) for the host and the on-board controllers, on the
# paper's robot and on two worn ones. Each row's emulator health (late steps, clock slips) and
# the load average are in its rehearse.json and in the printed summary: a run with slips was
# taken on a machine slower than real time. Usage (from the repository root, firmware built):
#   bash scripts/firmware_table.sh [OUT_DIR]
# then: python scripts/firmware_table.py OUT_DIR   (the markdown table)
set -euo pipefail
OUT=${1:-runs/firmware-table}
mkdir -p "$OUT"
PY=${PYTHON:-python}
ONLY=smc_b25,smc_b20,pid_k1_1_k2_1.5,pid_zn
WORN1=(--perturb youngs_modulus=-15% --perturb damping=-25% --perturb plate_mass=+30%)
WORN2=(--perturb youngs_modulus=-10% --perturb plate_mass=+40% --perturb valve_delay=+60%)
run() {  # name, then rehearse arguments
  local name=$1; shift
  echo "== $name: twin rehearse $*" >&2
  "$PY" -m twin.cli rehearse --json --no-rrd --overwrite --out "$OUT/$name" --only "$ONLY" "$@" \
    > "$OUT/$name.json"
}
# the default SMC (tracking) on the host and on the board, and the robust SMC on the board
run paper-host
run paper-board --on-board
run paper-board-robust --on-board --smc robust
run worn1-host "${WORN1[@]}"
run worn1-board --on-board "${WORN1[@]}"
run worn1-board-robust --on-board --smc robust "${WORN1[@]}"
run worn2-host "${WORN2[@]}"
run worn2-board --on-board "${WORN2[@]}"
run worn2-board-robust --on-board --smc robust "${WORN2[@]}"
"$PY" scripts/firmware_table.py "$OUT"
