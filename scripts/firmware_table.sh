#!/usr/bin/env bash
# Issue 21's table through the firmware: `twin rehearse` (compare through `twin emulate
# --firmware` beside the board-actuated twin) for the host and the on-board controllers, on the
# paper's robot and on worn ones. Each row's emulator health (late steps, clock slips, the
# host's measured command path) and the load average are in its rehearse.json and in the
# printed summary: a run with slips was taken on a machine slower than real time. Usage (from
# the repository root, firmware built):
#   bash scripts/firmware_table.sh [OUT_DIR]
#   ONLY=smc_b25,smc_b20 DESIGN=rig ROBOTS="paper worn3" bash scripts/firmware_table.sh OUT_DIR
# then: python scripts/firmware_table.py OUT_DIR   (the markdown table)
set -euo pipefail
OUT=${1:-runs/firmware-table}
mkdir -p "$OUT"
PY=${PYTHON:-python}
ONLY=${ONLY:-smc_b25,smc_b20,pid_k1_1_k2_1.5,pid_zn}
DESIGN=${DESIGN:-nominal}  # nominal, board, rig (twin rehearse --design)
ROBOTS=${ROBOTS:-paper worn1 worn2}
ROBUST=${ROBUST:-1}  # 1: also the robust SMC on the board
declare -A WORN=(
  [paper]=""
  [worn1]="--perturb youngs_modulus=-15% --perturb damping=-25% --perturb plate_mass=+30%"
  [worn2]="--perturb youngs_modulus=-10% --perturb plate_mass=+40% --perturb valve_delay=+60%"
  [worn3]="--perturb youngs_modulus=-20% --perturb damping=-30%"
  [worn4]="--perturb plate_mass=+60% --perturb valve_delay=+40%"
)
run() {  # name, then rehearse arguments
  local name=$1; shift
  echo "== $name: twin rehearse --design $DESIGN --only $ONLY $* ($(uptime))" >&2
  "$PY" -m twin.cli rehearse --json --no-rrd --overwrite --out "$OUT/$name" --only "$ONLY" \
    --design "$DESIGN" "$@" > "$OUT/$name.json"
}
for robot in $ROBOTS; do
  # shellcheck disable=SC2086  # the perturbations are words
  read -r -a P <<< "${WORN[$robot]}"
  # the default SMC (tracking) on the host and on the board, and the robust SMC on the board
  run "$robot-host" "${P[@]}"
  run "$robot-board" --on-board "${P[@]}"
  if [ "$ROBUST" = 1 ]; then run "$robot-board-robust" --on-board --smc robust "${P[@]}"; fi
done
"$PY" scripts/firmware_table.py "$OUT"
