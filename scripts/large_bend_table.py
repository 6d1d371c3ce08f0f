"""The body model's static bends against their references, old chord-tendon model beside the new.

    python scripts/large_bend_table.py

1. Gravity off: tip angle per kPa of one chamber against p A r L / EI (exact at any bend) for
   chambers 0 and 1 at the pressures that give 1, 5, 20, 35, 40, 55 deg.
2. Gravity on: the held bend against the planar elastica with the body's weight
   (``twin.physics.elastica``) at 5, 10 and 20 segments.
"""

from __future__ import annotations

import math
import sys

from twin.physics.body import BodyProperties
from twin.physics.config import BodyConfig, SimConfig, TwinConfig
from twin.physics.elastica import tip_angle_rad
from twin.physics.report import chamber_moment_nm, elastica_spec, static_tilt_rad


def main() -> int:
    cfg = TwinConfig(sim=SimConfig(gravity=False))
    per_pa = BodyProperties.of(cfg.body).bend_per_pa_rad
    print("| exact angle [deg] | pressure [kPa] | chamber | old error | new error |"
          " new out-of-plane [deg] |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for deg in (1, 5, 20, 35, 40, 55):
        p = math.radians(deg) / per_pa
        for ch in (0, 1):
            old, _ = static_tilt_rad(cfg, ch, p, legacy=True)
            new, direction = static_tilt_rad(cfg, ch, p)
            off = math.degrees(math.remainder(direction - math.radians(60 * ch + 180), 2 * math.pi))
            print(f"| {deg} | {p / 1e3:.2f} | {ch} | {100 * (old / math.radians(deg) - 1):+.3f}% |"
                  f" {100 * (new / math.radians(deg) - 1):+.3f}% | {off:+.3f} |")  # fmt: skip
    print()
    print("| pressure [kPa] | elastica [deg] | N=5 | N=10 | N=20 |")
    print("|---|---|---|---|---|")
    for kpa in (10, 20, 35, 50):
        cells = []
        for n in (5, 10, 20):
            c = TwinConfig(body=BodyConfig(n_segments=n), sim=SimConfig(physics_dt_s=0.0005))
            ref = tip_angle_rad(elastica_spec(c), chamber_moment_nm(c, kpa * 1e3))
            got, _ = static_tilt_rad(c, 0, kpa * 1e3)
            cells.append(f"{math.degrees(got):.3f} ({100 * (got / ref - 1):+.3f}%)")
        print(f"| {kpa} | {math.degrees(ref):.3f} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
