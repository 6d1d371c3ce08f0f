"""The asset folder (MuJoCo Menagerie layout): generated files up to date, both MJCF files load,
the scene adds only scenery, and dropping the light from robot.xml changes no physics."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np

from twin.physics.body import build_mjcf
from twin.physics.config import preset

ROOT = Path(__file__).resolve().parents[1]
ASSET = ROOT / "assets" / "soft_parallel_robot"


def test_asset_folder_is_what_the_script_writes():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "write_asset.py"), "--check"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Apache License" in (ASSET / "LICENSE").read_text()


def test_robot_and_scene_load_and_the_scene_adds_only_scenery():
    robot = mujoco.MjModel.from_xml_path(str(ASSET / "robot.xml"))
    scene = mujoco.MjModel.from_xml_path(str(ASSET / "scene.xml"))
    assert robot.nlight == 0 and scene.nlight >= 1 and scene.ncam == 1
    assert scene.ngeom == robot.ngeom + 1  # the floor
    assert mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_GEOM, "floor") >= 0
    for field in ("nbody", "njnt", "nv", "ntendon", "nu", "nsensor"):
        assert getattr(scene, field) == getattr(robot, field), field


def test_the_shipped_robot_has_the_builders_physics():
    shipped = mujoco.MjModel.from_xml_path(str(ASSET / "robot.xml"))
    built = mujoco.MjModel.from_xml_string(build_mjcf(preset("paper")))
    for field in ("body_mass", "body_inertia", "body_pos", "jnt_stiffness", "dof_damping",
                  "tendon_lengthspring", "actuator_gear", "site_pos"):  # fmt: skip
        np.testing.assert_array_equal(getattr(shipped, field), getattr(built, field), field)
    # one second of free swing from the same bend: same trajectory to the last bit
    out = []
    for m in (shipped, built):
        d = mujoco.MjData(m)
        d.qpos[: m.nq] = built.qpos0
        d.ctrl[0] = 20e3
        mujoco.mj_step(m, d, nstep=1000)
        out.append(d.qpos.copy())
    np.testing.assert_array_equal(out[0], out[1])
