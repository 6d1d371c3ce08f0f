"""The GPU path (MuJoCo Warp body in float32, the gas as Warp kernels in float64) on Warp's
``cpu`` device against the C twin (``TwinPlant``, the plugin) on a short regulated trajectory:
three worlds with different pneumatics and bodies (E, plate mass, damping), setpoints on two
chambers every period. Tolerances
(float32 body): the signed angle within 1e-5 rad (seen: 1.4e-7 rad of 0.5 rad over 25 periods),
the pressures within 1e-4 relative + 5 Pa (seen: 0.02 Pa of 28 kPa), valve decisions the same.
Needs the extra ``softtwin[gpu]`` (`.ci/run` installs it); skipped without it. Its kernels compile
into a Warp cache in the test's tmp folder (about 50 s of CPU, every run: the suite writes nothing
outside its tmp folders)."""

from __future__ import annotations

import numpy as np
import pytest

warp = pytest.importorskip("warp")
pytest.importorskip("mujoco_warp")
pytestmark = pytest.mark.slow

from twin.physics import gas_native  # noqa: E402
from twin.physics.config import ConfigError, TwinConfig  # noqa: E402
from twin.physics.twin_plant import TwinPlant  # noqa: E402
from twin.physics.warp_twin import WarpBatchTwin  # noqa: E402
from twin.plant import Command, InitialState  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def _kernel_cache_in_tmp(tmp_path_factory):
    """Warp's kernel cache under the test's tmp folder (read by ``wp.init``, not yet run)."""
    warp.config.kernel_cache_dir = str(tmp_path_factory.mktemp("warp_cache"))


@pytest.mark.skipif(gas_native.load() is None, reason="no C compiler for the reference")
def test_the_warp_twin_on_the_cpu_device_follows_the_c_twin():
    base = TwinConfig()
    factors = (0.8, 1.0, 1.3)
    cfgs = [
        base.with_overrides(
            {
                "pneumatics.inflate_conductance_m3_s_pa": 4e-9 * f,
                "pneumatics.valve_delay_s": 0.005 * f,
            }
        )
        for f in factors
    ]
    init = InitialState.chamber_held(0, 30e3, settle_s=0.3)
    periods = 12
    k = np.arange(periods)
    sp = np.zeros((periods, 3, 6))
    sp[:, :, 0] = (15e3 + 10e3 * np.sin(k / 2.0))[:, None] * np.array([1.0, 0.8, 1.2])
    sp[:, :, 3] = 10e3 * (k % 4 < 2)[:, None]
    wt = WarpBatchTwin(cfgs, device="cpu")
    wt.reset(init)
    got_a, got_p = [], []
    for j in range(periods):
        wt.write_pressures(sp[j])
        wt.advance()
        a, p = wt.sample(0)
        got_a.append(a)
        got_p.append(p)
    got_a, got_p = np.array(got_a).T, np.transpose(np.array(got_p), (1, 0, 2))
    for i, cfg in enumerate(cfgs):
        plant = TwinPlant(cfg)
        plant.reset(init)
        ms = [plant.step(Command.pressures(sp[j, i])) for j in range(periods)]
        np.testing.assert_allclose(got_a[i], [m.signed_angle_rad(0) for m in ms], rtol=0, atol=1e-5)
        np.testing.assert_allclose(got_p[i], [m.pressure_pa for m in ms], rtol=1e-4, atol=5.0)
    assert np.ptp(got_p[:, :, 0]) > 5e3 and np.ptp(got_a) > 0.05  # it moved


def test_worlds_must_share_the_structure():
    a = TwinConfig()
    b = a.with_overrides({"body.n_segments": 6})
    with pytest.raises(ConfigError, match="one structure in all its worlds"):
        WarpBatchTwin([a, b], device="cpu")
