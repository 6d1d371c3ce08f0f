"""The firmware built for the ATmega2560 (firmware/build.sh, run by .ci/run before pytest) and
its timing image run in simavr: sizes within 75 % of the chip, the controller runs on board
without a trip, and one SMC step takes under 1 ms of the 16 MHz CPU (cycle counts from the
cycle-accurate simulator, not wall-clock)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import bench_firmware  # noqa: E402

pytestmark = pytest.mark.skipif(
    shutil.which("avr-gcc") is None or shutil.which("simavr") is None,
    reason="AVR toolchain not installed: run firmware/build.sh",
)


def test_sizes_leave_a_quarter_of_the_chip() -> None:
    flash, ram = bench_firmware.sizes()
    assert 4096 < flash <= 0.75 * 262144
    assert 256 < ram <= 0.75 * 8192


def test_timing_image_runs_the_controller_on_the_simulated_chip() -> None:
    t = bench_firmware.run_timing()
    assert t["state"] == [1, 0]  # armed, no fault after 100 controlled periods
    assert t["tx_bytes_per_period"][0] > 60  # TELEMETRY and CTRL_STATUS every period
    smc_lo, smc_hi, smc_mean, n = t["smc_step"]
    assert n == 200 and 0 < smc_lo <= smc_mean <= smc_hi
    assert smc_hi < 16_000  # < 1 ms at 16 MHz: the goal (5 % of the 20 ms period)
    assert t["pid_step"][1] < smc_hi
    assert t["poll_step"][0] > smc_lo  # the tick's poll contains the step
    assert t["period"][1] < 0.5 * 16e6 * 0.02  # the whole period uses under half of 20 ms
