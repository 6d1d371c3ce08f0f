"""The on-board controllers in C (firmware/softtwin_rig/controller.c, float32) against the Python
controllers (float64): shared vectors (tests/vectors/controller.txt) and closed loops on exact
ARX plants, 1000 steps each.

Measure: max over steps of |u_C - u_Python| / (u_hi - u_lo), the difference relative to the
command range (80 kPa here), because a command near 0 Pa makes |u| a meaningless scale. Every
input given to both is float32-exact (as on the board), so the difference is the arithmetic only.
The library is built with the system gcc at test time: -std=c11 -O2 -ffp-contract=off (no fused
multiply-add, as the AVR has none) and, on x86, -msse2 -mfpmath=sse so float is really 32-bit.
"""

from __future__ import annotations

import ctypes
import math
import platform
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors"
SRC = ROOT / "firmware" / "softtwin_rig" / "controller.c"
RTOL = 1e-5  # of the command range

sys.path.insert(0, str(VECTORS))
import onboard  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    out = tmp_path_factory.mktemp("ctrl") / "libcontroller.so"
    flags = ["-std=c11", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror"]
    if platform.machine() in ("x86_64", "i686", "i386"):
        flags += ["-msse2", "-mfpmath=sse"]
    cmd = ["gcc", *flags, "-shared", "-fPIC", str(SRC), "-o", str(out)]
    build = subprocess.run(cmd, capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    from twin.rig.board.c_controller import declare_controller_api

    return declare_controller_api(ctypes.CDLL(str(out)))


class CController:
    """One C controller instance from a parameter image (the bytes the host uploads)."""

    def __init__(self, lib: ctypes.CDLL, kind: str, image: bytes) -> None:
        self.lib, self.kind = lib, kind
        size = lib.st_smc_state_size() if kind == "smc" else lib.st_pid_state_size()
        want = lib.st_smc_params_size() if kind == "smc" else lib.st_pid_params_size()
        assert len(image) == want
        self.state = ctypes.create_string_buffer(size)
        self.image = ctypes.create_string_buffer(image, len(image))
        init = lib.st_smc_init if kind == "smc" else lib.st_pid_init
        assert init(self.state, self.image) == 0
        self.u = ctypes.c_float()

    def reset(self, theta0: float, u0: float, ref0: float) -> None:
        if self.kind == "smc":
            self.lib.st_smc_reset(self.state, theta0, u0, 1, ref0)
        else:
            self.lib.st_pid_reset(self.state, theta0, 1, ref0)

    def step(self, theta: float, ref: float, applied: float | None = None) -> float:
        if self.kind == "smc":
            has = applied is not None
            rc = self.lib.st_smc_step(self.state, theta, ref, int(has),
                                      applied if has else 0.0, ctypes.byref(self.u))  # fmt: skip
        else:
            rc = self.lib.st_pid_step(self.state, theta, ref, ctypes.byref(self.u))
        assert rc == 0
        return self.u.value


def command_range(kind: str, image: bytes) -> float:
    lo, hi = np.frombuffer(image[4:12], dtype="<f4")
    return float(hi - lo)


def read_cases() -> list[tuple[str, str, bytes, tuple, list, np.ndarray]]:
    cases, cur = [], None
    for line in (VECTORS / "controller.txt").read_text().splitlines():
        f = line.split()
        if f[0] == "case":
            cur = (f[1], f[2], bytes.fromhex(f[3]), tuple(map(float, f[4:7])), [], [])
            cases.append(cur)
        elif f[0] == "step":
            cur[4].append((float(f[1]), float(f[2]), None if f[3] == "-" else float(f[3])))
            cur[5].append(float(f[4]))
    return [(n, k, im, r, s, np.array(u)) for n, k, im, r, s, u in cases]


def test_vectors_cover_clipping_switching_and_every_kind() -> None:
    cases = read_cases()
    assert {c[1] for c in cases} == {"smc", "pid"} and len(cases) == 10
    # the default robust SMC (reference model) is among them, with its 140-byte image
    robust = [c for c in cases if c[0].startswith("smc_robust_")]
    assert len(robust) == 3 and all(c[2][136] == 1 and len(c[2]) == 140 for c in robust)
    for name, kind, image, _, steps, u in cases:
        assert len(steps) == 1000, name
        span = command_range(kind, image)
        inside = np.abs(u) < 0.5 * span - 1.0  # neither clipped nor zero-only
        assert inside.sum() > 100, f"{name}: the sequence must exercise the unclipped law"


@pytest.mark.parametrize("index", range(10))
def test_recorded_sequences_match_python(lib: ctypes.CDLL, index: int) -> None:
    name, kind, image, reset, steps, u_py = read_cases()[index]
    c = CController(lib, kind, image)
    c.reset(*reset)
    u_c = np.array([c.step(t, r, ap) for t, r, ap in steps])
    rel = np.abs(u_c - u_py) / command_range(kind, image)
    assert rel.max() <= RTOL, f"{name}: max rel diff {rel.max():.3g} at step {rel.argmax()}"


def arx_closed_loop(drive, shadow, A, B, theta0: float, u0: float, delay: int, n: int = 1000):
    """The C controller ``drive(theta, ref, applied)`` closes the loop on an exact ARX plant
    (float64, SI) whose input is the command ``delay`` periods late; the Python controller
    ``shadow`` gets the same measurements and the same realised input (``u_applied_prev``), as
    the host would when it logs the board. Without this the two loops drift apart by the
    float32 rounding of theta amplified by the loop (1/B_0), which says nothing about the
    controller. Returns the commands (n,) of both."""
    y, v = [theta0] * len(A), [u0] * len(B)
    pending = [u0] * delay
    out_c, out_py = [], []
    for k in range(n):
        theta = onboard.f32(y[0])
        ref = onboard.f32(0.05 * math.sin(2 * math.pi * 0.4 * k * 0.02))
        applied = onboard.f32(pending[0]) if delay else (onboard.f32(v[0]) if k else None)
        u = drive(theta, ref, applied)
        out_c.append(u)
        out_py.append(shadow(theta, ref, applied))
        realised = pending[0] if delay else u
        pending = [*pending[1:], u] if delay else pending
        d = 1e-3 * math.sin(2 * math.pi * 0.9 * k * 0.02 + 1.0)
        v = [realised, *v[:-1]]
        y_next = sum(a * yy for a, yy in zip(A, y, strict=True))
        y_next += sum(b * vv for b, vv in zip(B, v, strict=True)) + d
        y = [y_next, *y[:-1]]
    return np.array(out_c), np.array(out_py)


@pytest.mark.parametrize(
    ("order", "unit", "delay", "a", "variant"),
    [("3,3", "SI", 0, 0.8, "paper"), ("3,3", "deg/kPa", 1, 0.8, "paper"),
     ("2,4", "SI", 2, 0.5, "paper"), ("3,3", "SI", 0, 0.8, "robust_steps"),
     ("3,3", "deg/kPa", 1, 0.8, "robust_steps"), ("2,4", "SI", 2, 0.5, "robust_steps"),
     ("3,3", "SI", 0, 0.8, "robust"), ("3,3", "deg/kPa", 1, 0.8, "robust"),
     ("2,4", "SI", 2, 0.5, "robust"), ("2,4", "deg/kPa", 0, 0.8, "robust"),
     ("3,3", "deg/kPa", 2, 0.8, "robust")],
)  # fmt: skip
def test_smc_closed_loop_on_exact_arx_plant(lib, order, unit, delay, a, variant) -> None:
    py, A, B = onboard._smc(order, unit, delay, a, variant)
    image = onboard.smc_image(py)
    c = CController(lib, "smc", image)
    theta0 = onboard.f32(0.4)
    u0 = onboard.f32(theta0 * (1.0 - sum(A)) / sum(B))
    py.reset(theta0, u0, theta_ref_rad=0.0)
    c.reset(theta0, u0, 0.0)
    shadow = lambda t, r, ap: py.step(t, r, u_applied_prev=ap)  # noqa: E731
    u_c, u_py = arx_closed_loop(c.step, shadow, A, B, theta0, u0, delay)
    span = command_range("smc", image)
    assert np.sum(np.abs(u_py) < 0.5 * span - 1.0) > 150  # inside the limits
    assert np.sum(u_py != 0.0) > 150  # and outside the robust variant's deadband
    rel = np.abs(u_c - u_py) / span
    assert rel.max() <= RTOL, f"max rel diff {rel.max():.3g} at step {rel.argmax()}"


def test_pid_closed_loop_on_exact_arx_plant(lib: ctypes.CDLL) -> None:
    from controllers.pid import PidController, PidParams

    p = PidParams(dt=0.02, k1=3.0, k2=4.0, gain_pa_per_rad_s=2e4, epsilon_rad_s=0.05,
                  brake_only=False, p_max_pa=40e3)  # fmt: skip
    py = PidController(p)
    c = CController(lib, "pid", onboard.pid_image(py))
    A, B = [1.6, -0.68], [1e-6, 0.5e-6]
    py.reset(0.4, theta_ref_rad=0.0)
    c.reset(0.4, 0.0, 0.0)
    u_c, u_py = arx_closed_loop(c.step, lambda t, r, ap: py.step(t, r), A, B, 0.4, 0.0, 0)
    assert np.sum(np.abs(u_py) > 1.0) > 100
    rel = np.abs(u_c - u_py) / 80e3
    assert rel.max() <= RTOL, f"max rel diff {rel.max():.3g} at step {rel.argmax()}"


def test_bad_parameters_are_refused(lib: ctypes.CDLL) -> None:
    py, _, _ = onboard._smc("3,3", "SI", 0, 0.8, "robust")
    state = ctypes.create_string_buffer(lib.st_smc_state_size())

    def init(edit) -> int:
        image = bytearray(onboard.smc_image(py))
        edit(image)
        return lib.st_smc_init(state, ctypes.create_string_buffer(bytes(image), 140))

    assert init(lambda im: None) == 0
    assert init(lambda im: im.__setitem__(slice(84, 88), bytes(4))) == 6  # B_0 = 0 (word 21)
    assert init(lambda im: im.__setitem__(128, 9)) == 4  # n = 9 > ST_MAX_ORDER
    one = struct.pack("<f", 1.0)
    assert init(lambda im: im.__setitem__(slice(132, 136), one)) == 11  # tracking pole 1
    nan = struct.pack("<f", math.nan)
    assert init(lambda im: im.__setitem__(slice(132, 136), nan)) == 1  # not finite
    assert init(lambda im: im.__setitem__(136, 0x04)) == 11  # unknown option bit
    assert init(lambda im: im.__setitem__(138, 1)) == 11  # reserved byte


def test_legacy_image_runs_the_same_law_as_the_full_one(lib: ctypes.CDLL) -> None:
    """A board of firmware 0.1 takes the first 132 bytes (no options): for an SMC without the
    reference model the full image and the legacy one (options read as 0) give the same
    commands bit for bit; the default robust SMC has no legacy image."""
    from twin.rig import RigError
    from twin.rig.board.c_controller import CController as HostController

    py, _, _ = onboard._smc("3,3", "deg/kPa", 1, 0.8, "robust_steps")
    full, legacy = onboard.smc_image(py), onboard.smc_image(py, legacy=True)
    assert len(full) == 140 and len(legacy) == 132 and full[:132] == legacy
    a, b = HostController(1, full), HostController(1, legacy)
    assert a.init_code == b.init_code == 0
    a.reset(0.4, 100.0, 0.0)
    b.reset(0.4, 100.0, 0.0)
    for k in range(200):
        th = onboard.f32(0.4 * math.cos(0.05 * k))
        assert a.step(th, 0.0, 100.0 + k) == b.step(th, 0.0, 100.0 + k)
    with pytest.raises(RigError, match=r"firmware 0\.2"):
        onboard.smc_image(onboard._smc("3,3", "SI", 0, 0.8, "robust")[0], legacy=True)
