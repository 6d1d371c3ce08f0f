"""Write the default robot's MJCF and its parameter table to assets/soft_parallel_robot/.

    python scripts/write_asset.py          # rewrite
    python scripts/write_asset.py --check  # exit 1 if the shipped files differ from the builder

The README's text outside the generated table is kept.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

from twin.physics.body import ROBOT_NAME, BodyProperties, build_mjcf, fastest_mode_hz
from twin.physics.config import SECTIONS, preset, stable_step_limit_s

ROOT = Path(__file__).resolve().parents[1]
ASSET = ROOT / "assets" / ROBOT_NAME
BEGIN, END = "<!-- BEGIN GENERATED TABLE -->", "<!-- END GENERATED TABLE -->"


def parameter_table() -> str:
    cfg = preset("paper")
    rows = ["| parameter | value | unit | source or assumption |", "|---|---|---|---|"]
    for section in SECTIONS:
        sec = getattr(cfg, section)
        for f in fields(sec):
            md = f.metadata
            rows.append(
                f"| `{section}.{f.name}` | {getattr(sec, f.name)} | {md.get('unit', '')} |"
                f" {md.get('source', '')}: {md.get('help', '')} |"
            )
    p = BodyProperties.of(cfg.body)
    rows += [
        "",
        "Derived (``twin model`` prints these with their beam-theory references):",
        "",
        f"- section area {p.section.area_m2:.4g} m^2,"
        f" second moment I {p.section.second_moment_m4:.4g} m^4,"
        f" EI {p.bending_stiffness_nm2:.4g} N m^2",
        f"- body mass {p.body_mass_kg * 1e3:.2f} g, total with plate {p.total_mass_kg * 1e3:.2f} g",
        f"- joint stiffness EI/l {p.joint_stiffness_nm_rad:.4g} N m/rad, damping beta*EI/l"
        f" {p.joint_damping_nms_rad:.4g} N m s/rad,"
        f" chamber area {p.section.chamber_area_m2:.4g} m^2",
        f"- fastest mode of the undamped chain {fastest_mode_hz(cfg.body):.1f} Hz: physics step"
        f" allowed up to {stable_step_limit_s(cfg.body, cfg.sim.integrator) * 1e3:.3g} ms"
        f" ({cfg.sim.integrator}, 0.8 of the stability limit 2 / omega_max)",
    ]
    return "\n".join(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    xml = build_mjcf(preset("paper"))
    readme_path = ASSET / "README.md"
    readme = (
        readme_path.read_text() if readme_path.exists() else f"# {ROBOT_NAME}\n\n{BEGIN}\n{END}\n"
    )
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new_readme = f"{head}{BEGIN}\n{parameter_table()}\n{END}{tail}"
    if args.check:
        ok = (ASSET / "robot.xml").read_text() == xml and readme == new_readme
        print(
            "asset up to date"
            if ok
            else "asset differs from the builder: run scripts/write_asset.py"
        )
        return 0 if ok else 1
    ASSET.mkdir(parents=True, exist_ok=True)
    (ASSET / "robot.xml").write_text(xml)
    readme_path.write_text(new_readme)
    print(f"wrote {ASSET / 'robot.xml'} and {readme_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
