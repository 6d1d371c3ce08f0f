"""Write the default robot's asset folder (laid out as MuJoCo Menagerie's) into assets/.

    python scripts/write_asset.py          # rewrite
    python scripts/write_asset.py --check  # exit 1 if the shipped files differ from the builder

Files: ``robot.xml`` (the builder's MJCF of the ``paper`` preset without its light: the scene
lights it), ``scene.xml`` (light, floor, camera; includes ``robot.xml``), ``LICENSE`` (the
repository's Apache-2.0) and the parameter table of ``README.md`` (its other text is kept).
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
# The floor sits at the bottom of the clamp (z = -10 mm); contacts are off in robot.xml, so it is
# scenery. The camera looks at the body's middle from the front right.
SCENE_XML = f"""<mujoco model="{ROBOT_NAME} scene">
  <!-- written by scripts/write_asset.py; the robot itself is robot.xml -->
  <include file="robot.xml"/>
  <statistic center="0 0 0.05" extent="0.15"/>
  <visual>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <global azimuth="135" elevation="-20"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.35 0.45 0.6" rgb2="0.05 0.05 0.1"
             width="256" height="1536"/>
    <texture name="floor" type="2d" builtin="checker" mark="edge" rgb1="0.22 0.25 0.3"
             rgb2="0.16 0.18 0.22" markrgb="0.6 0.6 0.6" width="256" height="256"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="20 20" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light name="key" type="directional" pos="0.3 -0.4 0.8" dir="-0.3 0.4 -0.8"/>
    <light name="fill" pos="-0.3 0.3 0.4" dir="0.5 -0.5 -0.5" diffuse="0.3 0.3 0.3"
           castshadow="false"/>
    <geom name="floor" type="plane" size="0.5 0.5 0.01" pos="0 0 -0.01" material="floor"
          contype="0" conaffinity="0"/>
    <camera name="overview" pos="0.3 -0.3 0.15" xyaxes="0.7071 0.7071 0 -0.236 0.236 0.943"/>
  </worldbody>
</mujoco>
"""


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


def robot_xml() -> str:
    """The builder's MJCF of the ``paper`` preset without its ``<light>`` (``scene.xml`` has one).

    The light is the only element dropped: it changes nothing the physics computes (a test
    compares the compiled models).
    """
    lines = build_mjcf(preset("paper")).splitlines(keepends=True)
    return "".join(x for x in lines if not x.lstrip().startswith("<light "))


def expected_files() -> dict[str, str]:
    """File name -> the text the asset folder must hold (README: see ``main``)."""
    return {
        "robot.xml": robot_xml(),
        "scene.xml": SCENE_XML,
        "LICENSE": (ROOT / "LICENSE").read_text(),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args()
    files = expected_files()
    readme_path = ASSET / "README.md"
    readme = (
        readme_path.read_text() if readme_path.exists() else f"# {ROBOT_NAME}\n\n{BEGIN}\n{END}\n"
    )
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    new_readme = f"{head}{BEGIN}\n{parameter_table()}\n{END}{tail}"
    if args.check:
        ok = readme == new_readme and all(
            (ASSET / name).is_file() and (ASSET / name).read_text() == text
            for name, text in files.items()
        )
        print(
            "asset up to date"
            if ok
            else "asset differs from the builder: run scripts/write_asset.py"
        )
        return 0 if ok else 1
    ASSET.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (ASSET / name).write_text(text)
    readme_path.write_text(new_readme)
    print(f"wrote {', '.join(files)} and README.md in {ASSET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
