"""The firmware built for the ATmega2560 (firmware/build.sh, run by .ci/run before pytest) and
its timing image run in simavr: sizes within 75 % of the chip, the controller runs on board
without a trip, and one SMC step takes under 1 ms of the 16 MHz CPU (cycle counts from the
cycle-accurate simulator, not wall-clock)."""

from __future__ import annotations

import shutil
import struct
import sys
from pathlib import Path

import numpy as np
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
    tr_lo, tr_hi, tr_mean, tr_n = t["track_step"]  # the default on-board SMC (kind 3)
    assert tr_n == 200 and 0 < tr_lo <= tr_mean <= tr_hi < 16_000
    assert t["poll_step"][0] > smc_lo  # the tick's poll contains the step
    assert t["period"][1] < 0.5 * 16e6 * 0.02  # the whole period uses under half of 20 ms


def _host_commands(tmp_path: Path) -> np.ndarray:
    """The timed loop of timing_main.cpp (SMC on a float32 ARX plant) with controller.c built
    by the host gcc; every plant operation in numpy float32, in the C order."""
    import ctypes
    import subprocess

    so = tmp_path / "libcontroller.so"
    src = ROOT / "firmware" / "softtwin_rig" / "controller.c"
    subprocess.run(["gcc", "-std=c11", "-O2", "-ffp-contract=off", "-shared", "-fPIC", str(src),
                    "-o", str(so)], check=True)  # fmt: skip
    lib = ctypes.CDLL(str(so))
    f = np.float32
    T, m, b, k = f(0.02), f(1.0), f(12.0), f(36.0)
    c1, c2, c3 = m / (T * T), f(-2.0) * m / (T * T) - b / T, m / (T * T) + b / T + k
    A, B = [f(1.6), f(-0.68)], [f(2.0e-6), f(1.0e-6)]
    words = [T, -50000.0, 50000.0, 1.5707964, 1.0, 1.0, 0.0, 0.0, c1, c2, c3, 40.0, 50.0]
    words += [*A, *[0.0] * 6, *B, *[0.0] * 6, 1.0, 1.0, 0.0]
    image = struct.pack("<32f4B", *[float(w) for w in words], 2, 2, 1, 0) + bytes(8)
    state = ctypes.create_string_buffer(lib.st_smc_state_size())
    lib.st_smc_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.st_smc_reset.argtypes = [ctypes.c_void_p, *[ctypes.c_float] * 2, ctypes.c_int,
                                 ctypes.c_float]  # fmt: skip
    lib.st_smc_step.argtypes = [ctypes.c_void_p, ctypes.c_float, ctypes.c_float, ctypes.c_int,
                                ctypes.c_float, ctypes.POINTER(ctypes.c_float)]  # fmt: skip
    assert lib.st_smc_init(state, ctypes.create_string_buffer(image, 140)) == 0
    lib.st_smc_reset(state, 0.5, 0.0, 1, 0.0)
    y, v, out, u = [f(0.5), f(0.5)], [f(0.0), f(0.0)], [], ctypes.c_float()
    for _ in range(200):
        assert lib.st_smc_step(state, float(y[0]), 0.0, 1, float(v[0]), ctypes.byref(u)) == 0
        out.append(u.value)
        y_next = A[0] * y[0] + A[1] * y[1] + B[0] * v[0] + B[1] * v[1]
        y, v = [y_next, y[0]], [f(u.value), v[0]]
    return np.array(out, dtype=np.float32)


def test_avr_float_commands_equal_the_host_build(tmp_path: Path) -> None:
    """avr-libc's float32 against x86 SSE float32 on the same 200-step closed loop: the AVR's
    commands are those of the host build that the Python agreement tests check."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    avr = np.array(bench_firmware.run_timing()["u_bits"], dtype=np.uint32).view(np.float32)
    host = _host_commands(tmp_path)
    assert avr.shape == host.shape == (200,)
    assert np.sum(np.abs(host) < 49_000) > 50  # not only clipped values
    rel = np.abs(avr.astype(float) - host.astype(float)) / 100e3  # of the command range
    assert rel.max() <= 1e-6, f"max rel diff {rel.max():.3g} at step {rel.argmax()}"
