"""The markdown table of scripts/firmware_table.sh's rehearse runs (one JSON per row):
overshoot / residual vibration [deg] / settling [s] through the firmware, the board-actuated
twin beside it, and each run's emulator health and load.

    python scripts/firmware_table.py runs/firmware-table
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ORDER = ["open", "smc_b25", "smc_b20", "pid_k1_1_k2_1.5", "pid_zn"]


def cell(m: dict | None) -> str:
    if not m:
        return "-"
    s = m.get("settling_time_s")
    st = "never" if s is None or not m.get("settled", True) else f"{s:.2f}"
    return f"{m['overshoot_deg']:.1f}/{m['residual_vibration_deg']:.1f}/{st}"


def main(folder: str) -> int:
    rows = sorted(Path(folder).glob("*.json"))
    print("| run | " + " | ".join(ORDER) + " | emulator (late steps, slips, load 1 min; board) |")
    print("|---|" + "---|" * (len(ORDER) + 1))
    for path in rows:
        try:
            info = json.loads(path.read_text())
        except json.JSONDecodeError:
            continue
        fw, tw, h = info["firmware"], info["twin_board_actuation"], info["emulator"]
        health = (f"{h['late_steps']} late, {h['slips']} slips ({h['slipped_s']} s),"
                  f" load {h['load_average_1min'][0]}-{h['load_average_1min'][1]}"
                  f" on {h['cpus']} CPUs")  # fmt: skip
        hp = h.get("host_path_ms")
        if hp:  # the host's commands at the board after their sample, measured in the run
            health += f"; host path {hp['median']:.1f} ms ({hp['p10']:.1f}-{hp['p90']:.1f})"
        health += f"; design {info.get('design', 'nominal')}"
        # on the board: its steps and those on an older step's CTRL_REF (host rows: none)
        board = [b for b in (info.get("board") or {}).values() if b]
        if board:
            health += (f"; board steps {min(b['steps'] for b in board)}-"
                       f"{max(b['steps'] for b in board)}, late refs"
                       f" {sum(b['late_refs'] for b in board)}")  # fmt: skip
        print(f"| {path.stem} firmware | " + " | ".join(cell(fw.get(k)) for k in ORDER)
              + f" | {health} |")  # fmt: skip
        print(f"| {path.stem} twin, board actuation | "
              + " | ".join(cell(tw.get(k)) for k in ORDER) + " | |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "runs/firmware-table"))
