"""The tracking SMC on the board (firmware controller.c st_track_*, float32) against the Python
TrackingSmc (controllers/smc_tracking.py, float64, the reference), on recorded closed loops
(tests/vectors/track.txt).

The board runs only the feedback; the feedforward u_ff and the delayed target it is given come
from a SHADOW TrackingSmc stepped with no measurement (theta = 0), as the host computes them
(twin.rig.host.onboard). The reference commands come from a second TrackingSmc stepped with the
measured angles, so the test checks both that the split is exact (u_ff and the target do not
depend on the measurement) and the C arithmetic. Measure: max |u_C - u_Python| / (u_hi - u_lo).
"""

from __future__ import annotations

import ctypes
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors"
SRC = ROOT / "firmware" / "softtwin_rig" / "controller.c"
RTOL = 1e-5  # of the command range (80 kPa): float32 rounding of u_ff, target and theta

sys.path.insert(0, str(VECTORS))
import onboard  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    out = tmp_path_factory.mktemp("track") / "libcontroller.so"
    flags = ["-std=c11", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror"]
    if platform.machine() in ("x86_64", "i686", "i386"):
        flags += ["-msse2", "-mfpmath=sse"]
    build = subprocess.run(["gcc", *flags, "-shared", "-fPIC", str(SRC), "-o", str(out)],
                           capture_output=True, text=True)  # fmt: skip
    assert build.returncode == 0, build.stderr
    from twin.rig.board.c_controller import declare_controller_api

    return declare_controller_api(ctypes.CDLL(str(out)))


def read_cases() -> list[tuple[str, bytes, tuple, np.ndarray, np.ndarray]]:
    """(name, image, reset, steps (theta, u_ff, target), u Python) of track.txt."""
    cases: list = []
    for line in (VECTORS / "track.txt").read_text().splitlines():
        f = line.split()
        if f[0] == "case":
            cases.append((f[1], bytes.fromhex(f[2]), tuple(map(float, f[3:6])), [], []))
        elif f[0] == "step":
            cases[-1][3].append(tuple(map(float, f[1:4])))
            cases[-1][4].append(float(f[4]))
    return [(n, im, r, np.array(s), np.array(u)) for n, im, r, s, u in cases]


def run_c(lib: ctypes.CDLL, image: bytes, reset: tuple, steps: np.ndarray) -> np.ndarray:
    state = ctypes.create_string_buffer(lib.st_track_state_size())
    buf = ctypes.create_string_buffer(image, len(image))
    assert lib.st_track_params_size() == len(image) == 36
    assert lib.st_track_init(state, buf) == 0
    lib.st_track_reset(state, reset[0], reset[1])
    u = ctypes.c_float()
    out = []
    for theta, u_ff, target in steps:
        assert lib.st_track_set_next(state, u_ff, target) == 0
        assert lib.st_track_step(state, theta, ctypes.byref(u)) == 0
        out.append(u.value)
    return np.array(out)


def test_vectors_are_current_and_exercise_the_law() -> None:
    cases = read_cases()
    assert [c[0] for c in cases] == [c[0] for c in onboard.track_cases()]
    for name, image, _, steps, u in cases:
        lo, hi = np.frombuffer(image[4:12], dtype="<f4")
        assert len(steps) == 1000, name
        assert (np.abs(u) > 0).sum() > 100, f"{name}: the deadband must not hold every step"
        assert (u == 0).sum() > 10, f"{name}: the deadband must act"
        assert (np.abs(u) < 0.5 * (hi - lo)).all(), name


@pytest.mark.parametrize("index", range(3))
def test_board_feedback_with_host_feedforward_equals_the_python_law(lib, index: int) -> None:
    name, image, reset, steps, u_py = read_cases()[index]
    u_c = run_c(lib, image, reset, steps)
    lo, hi = np.frombuffer(image[4:12], dtype="<f4")
    rel = np.abs(u_c - u_py) / float(hi - lo)
    # a command at the deadband's edge may round to 0 on one side only: allow one such step
    edge = rel > RTOL
    assert edge.sum() <= 1, f"{name}: max rel diff {rel.max():.3g} at step {rel.argmax()}"
    assert np.median(rel) < 1e-7


def test_refuses_bad_parameters_and_targets(lib: ctypes.CDLL) -> None:
    _, image, reset, _, _ = read_cases()[0]
    state = ctypes.create_string_buffer(lib.st_track_state_size())
    for off, value, code in ((20, b"\x00\x00\x00\x00", 3), (32, b"\x04", 4), (33, b"\x01", 4)):
        bad = bytearray(image)
        bad[off : off + len(value)] = value  # phi = 0; span 4; a reserved byte set
        assert lib.st_track_init(state, ctypes.create_string_buffer(bytes(bad), 36)) == code
    assert lib.st_track_init(state, ctypes.create_string_buffer(image, 36)) == 0
    lib.st_track_reset(state, reset[0], reset[1])
    limit = float(np.frombuffer(image[12:16], dtype="<f4")[0])
    assert lib.st_track_set_next(state, 0.0, limit * 1.01) == 2  # ST_BAD_REF
    assert lib.st_track_set_next(state, float("nan"), 0.0) == 3
    u = ctypes.c_float()
    assert lib.st_track_step(state, limit * 1.01, ctypes.byref(u)) == 1  # ST_BAD_THETA
