"""The reachable impedances of the nominal twin (docs/control.md, docs/img/reachable.png).

Identifies the tracking SMC's model (ARX from the signed command) on the twin of ``--config``
(default: the paper preset), then for m in 0.5, 1, 2, 4 and a grid of b and k_bar computes the
smallest eq. 7 tracking RMS over the first second that commands within +-supply give on that
model from the deactuation's hold (``twin.experiments.reachable``). Writes the figure and a
JSON of the grid::

    .venv/bin/python scripts/reachable_figure.py --out docs/img/reachable.png
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from twin.experiments.identification import identify_command_model
from twin.experiments.reachable import reachable_grid
from twin.figures.reachable import write_reachable_figure
from twin.physics.config import load_config, preset


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="TOML config (default: the paper preset)")
    ap.add_argument("--out", default="reachable.png", help="figure path (a .json beside it)")
    args = ap.parse_args()
    cfg = load_config(args.config) if args.config else preset("paper")
    model = identify_command_model(cfg)
    u0 = cfg.experiment.actuation_pressure_pa
    theta0 = u0 * float(np.sum(model.B)) / (1.0 - float(np.sum(model.A)))
    grid = reachable_grid(
        model,
        theta0,
        u0,
        cfg.pneumatics.supply_pressure_pa,
        [0.5, 1.0, 2.0, 4.0],
        [float(b) for b in np.arange(0.0, 62.5, 2.5)],
        [float(k) for k in np.geomspace(100.0, 5000.0, 24)],
    )
    out = Path(args.out)
    title = (
        f"reachable impedances: commands within +-{cfg.pneumatics.supply_pressure_pa / 1e3:g} kPa"
        f" on the identified model, release from {math.degrees(theta0):.1f} deg"
    )
    write_reachable_figure(out, grid, title)
    data = {**grid, "rms_deg": np.asarray(grid["rms_deg"]).tolist(),
            "reachable": np.asarray(grid["reachable"]).tolist()}  # fmt: skip
    out.with_suffix(".json").write_text(json.dumps(data, indent=1) + "\n")
    share = float(np.mean(grid["reachable"]))
    print(f"{out}: {share:.0%} of the grid reachable within 1 deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
