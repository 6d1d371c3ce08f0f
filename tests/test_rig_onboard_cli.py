"""``twin simulate --rig <pty> --on-board`` against ``twin emulate`` in a separate process: the
controller runs on the (virtual) board, whose commands come from the firmware's controller.c.

Checks: the commands in the run's CSV equal what the Python controller (float64, designed the
same way on the host) gives for the angles the board used and the pressures it measured (1e-5 of
the command range); the refusals (no --rig, a v1 board, a controller without an on-board port)
are one line with exit 2; sensor-link loss and the watchdog (the host stalls) still end an
on-board run with all valves exhausted.
"""

from __future__ import annotations

import csv
import math
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_rig_support import Emulator, env

from controllers.arx_model import ArxModel
from controllers.pid import PidController, PidParams
from twin.experiments.design import ControllerDesign
from twin.experiments.episode import DeactuationSpec, run_deactuation
from twin.physics.config import TwinConfig
from twin.plant import PlantError
from twin.rig import RigError
from twin.rig.host.plant import RigPlant

pytestmark = pytest.mark.slow  # a virtual rig in another process per test, runs over a real pty

RTOL = 1e-5  # of the command range u_hi - u_lo
DEG = math.pi / 180


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def twin(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                          text=True, cwd=cwd, env=env(), timeout=180)  # fmt: skip


def rows(folder: Path) -> tuple[int, list[dict[str, float]]]:
    with (folder / "timeseries.csv").open() as fh:
        head = fh.readline()
        release = int(head.rsplit("release sample", 1)[1])
        return release, [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


@pytest.fixture
def model_file(tmp_path: Path) -> Path:
    # first-order model of test_rig_support.FirstOrderPlant's tilt (0.5 deg/kPa, tau 0.15 s)
    a = math.exp(-0.02 / 0.15)
    m = ArxModel(A=[a], B=[(1 - a) * math.radians(0.5) / 1e3], dt=0.02, residual_bound=2e-4)
    return m.save(tmp_path / "arx.json")


def board_steps(folder: Path) -> list[dict[str, float]]:
    with (folder / "board_status.csv").open() as fh:
        return [{k: float(v or "nan") for k, v in r.items()} for r in csv.DictReader(fh)]


def replay(ctrl, folder: Path, feed: bool) -> float:
    """Largest |u_board - u_python| / range over every step the board reported, the Python
    controller fed the angle the board used and the pressure it measured at the previous tick;
    also checks that each row of timeseries.csv logs the board's command of its step."""
    release, rs = rows(folder)
    steps = board_steps(folder)
    u0 = rs[release]["command_kpa"] * 1e3
    lo, hi = -ctrl.params.p_max_pa, ctrl.params.p_max_pa
    for k, st in enumerate(steps, start=1):
        assert st["steps"] == k  # every step reported, none lost on the pty

    def worst_from(theta0: float) -> float:
        ctrl.reset(f32(theta0), u0, theta_ref_rad=0.0)
        worst, p_prev = 0.0, None
        for st in steps:
            th = st["theta_rad"]
            u = ctrl.step(th, 0.0, u_applied_prev=p_prev) if feed else ctrl.step(th, 0.0)
            worst = max(worst, abs(u - st["u_pa"]) / (hi - lo))
            p_prev = st["p_signed_pa"]
        return worst

    # The board resets at the angle it measures at CTRL_START, which it does not report: the
    # release row's sample, or, when the next sample arrived before CTRL_START, that one (the
    # next row's). One of the two must reproduce every step.
    worst = min(worst_from(rs[j]["signed_angle_deg"] * DEG) for j in (release, release + 1))
    # 2 s of release is 100 board steps; the host ends the run on its own clock, so a loaded
    # host may stop it a step or two before the board's 100th (none is lost: see above)
    assert len(steps) >= 95
    by_step = {int(st["steps"]): st for st in steps}
    logged = [r for r in rs[release + 1 :] if not math.isnan(r["board_steps"])]
    assert len(logged) >= 90  # rows whose sample is the one the board's step used
    for r in logged:
        st = by_step[int(r["board_steps"])]
        assert r["command_kpa"] * 1e3 == pytest.approx(st["u_pa"], rel=1e-8, abs=1e-6)
        assert st["theta_rad"] == pytest.approx(r["signed_angle_deg"] * DEG, abs=1e-6)
    return worst


def test_on_board_smc_and_pid_commands_match_python(tmp_path: Path, model_file: Path) -> None:
    with Emulator("--pressure-sensors", "all") as emu:
        smc = twin("simulate", "--rig", emu.path, "--on-board", "--controller", "smc",
                   "--smc", "paper", "--model", str(model_file), "--no-rrd", "--json",
                   "--out", "smc", cwd=tmp_path)  # fmt: skip
        assert smc.returncode == 0, smc.stderr
        pid = twin("simulate", "--rig", emu.path, "--on-board", "--controller", "pid",
                   "--k1", "3", "--k2", "4", "--pid-gain", "0.05", "--no-rrd", "--json",
                   "--out", "pid", cwd=tmp_path)  # fmt: skip
        assert pid.returncode == 0, pid.stderr
        # the robust SMC (reference model, d_hat mean and low-pass, gain decay, deadband) runs
        # on the board too (the tracking default: test_on_board_default_tracking_smc_...)
        robust = twin("simulate", "--rig", emu.path, "--on-board", "--controller", "smc",
                      "--smc", "robust", "--model", str(model_file), "--no-rrd", "--json",
                      "--out", "robust", cwd=tmp_path)  # fmt: skip
        assert robust.returncode == 0, robust.stderr
    design = ControllerDesign(TwinConfig(), model=ArxModel.load(model_file))
    ctrl = design.controller("smc", {"m": 1.0, "b": 20.0, "k_bar": 500.0, "variant": "paper"})
    u = np.array([st["u_pa"] for st in board_steps(tmp_path / "smc")])
    assert np.ptp(u) > 5e3 and (u < 0).any()  # the commands vary: a real test of the arithmetic
    worst_smc = replay(ctrl, tmp_path / "smc", feed=True)
    rob = design.controller("smc", {"m": 1.0, "b": 20.0, "k_bar": 500.0, "variant": "robust"})
    assert rob.params.variant == "robust" and rob.params.reference_model
    u = np.array([st["u_pa"] for st in board_steps(tmp_path / "robust")])
    # it acts outside its deadband before settling into it (how many steps depends on when the
    # real-time samples land: 8 to 17 seen); the agreement below covers every step
    assert np.ptp(u) > 5e3 and np.sum(u != 0.0) >= 5
    worst_rob = replay(rob, tmp_path / "robust", feed=True)
    p = {"k1": 3.0, "k2": 4.0, "gain_pa_per_rad_s": 0.05e3 / DEG, "epsilon_rad_s": 0.0}
    worst_pid = replay(ControllerDesign(TwinConfig()).controller("pid", p), tmp_path / "pid", False)
    print(f"on-board vs Python: SMC paper {worst_smc:.3g}, robust {worst_rob:.3g},"
          f" PID {worst_pid:.3g} of the range")  # fmt: skip
    assert worst_smc <= RTOL and worst_rob <= RTOL and worst_pid <= RTOL
    status = (tmp_path / "smc" / "rig_status.json").read_text()
    assert '"exhaust_all": "confirmed"' in status and '"disarm": "confirmed"' in status


@pytest.mark.parametrize("kappa", [None, 1.4])
def test_on_board_default_tracking_smc_matches_python(tmp_path: Path, kappa) -> None:
    """The default SMC (tracking) on the board: the host sends its shadow's feedforward and
    target in the 12-byte CTRL_REF, the board's controller.c runs the feedback; every board
    step equals the Python TrackingSmc (designed the same way, stepped on the board's angles).
    ``kappa``: the model's hold says the robot is kappa times as compliant as its design twin,
    so the feedback's K is K / kappa after the hold: the host uploads that image again."""
    a = math.exp(-0.02 / 0.15)  # test_rig_support.FirstOrderPlant, as an ARX from the command
    meta: dict = {"command_to_input_delay": 0}
    if kappa is not None:  # the design twin's hold: 0.5 deg/kPa / kappa (the plant's: 0.5)
        u0 = TwinConfig().experiment.actuation_pressure_pa
        meta["hold"] = {"theta0_rad": math.radians(0.5) / 1e3 * u0 / kappa, "u0_pa": u0}
    model = ArxModel(A=[a], B=[(1 - a) * math.radians(0.5) / 1e3], dt=0.02, meta=meta)
    path = model.save(tmp_path / "cmd_arx.json")
    with Emulator("--pressure-sensors", "all") as emu:
        r = twin("simulate", "--rig", emu.path, "--on-board", "--controller", "smc", "--model",
                 str(path), "--no-rrd", "--json", "--out", "track", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    ctrl = ControllerDesign(TwinConfig(), model=ArxModel.load(path)).controller(
        "smc", {"m": 1.0, "b": 20.0, "k_bar": 500.0}
    )
    assert type(ctrl).__name__ == "TrackingSmc"
    u = np.array([st["u_pa"] for st in board_steps(tmp_path / "track")])
    assert np.ptp(u) > 5e3 and np.sum(u != 0.0) >= 5
    worst = replay(ctrl, tmp_path / "track", feed=False)
    print(f"on-board tracking SMC vs Python: {worst:.3g} of the range")
    assert worst <= RTOL
    k_full = ctrl.params.damping_gain_pa_per_rad_s * ctrl.params.boundary_layer_rad_s
    if kappa is not None:  # the replay's reset saw the same hold: the softened K ran on board
        assert ctrl.hold_ratio == pytest.approx(kappa, rel=0.02)
        assert ctrl.switching_gain_pa == pytest.approx(k_full / ctrl.hold_ratio, rel=1e-12)
    # the board held the host's values by step (CAP_REF_STEP): each step ran on its own
    assert all(st["ref_step"] == st["steps"] for st in board_steps(tmp_path / "track"))


def test_on_board_with_a_terminal_as_stderr(tmp_path: Path) -> None:
    """With stderr a terminal the progress bar wraps the plant; ``--on-board`` still runs on
    the board (it once exited 2, "--on-board: allowed only with --rig PORT", because the bar's
    wrapper hid the rig plant the on-board code looked for). stderr here is a real pty."""
    import fcntl
    import os
    import pty
    import termios
    import threading

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal's size
    chunks: list[bytes] = []

    def drain() -> None:  # the child must never block on a full pty
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: every writer closed its end
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    with Emulator("--pressure-sensors", "all") as emu:
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "twin.cli", "simulate", "--rig", emu.path, "--on-board",
                 "--controller", "pid", "--k1", "3", "--k2", "4", "--pid-gain", "0.05",
                 "--no-rrd", "--out", "tty"],
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, cwd=tmp_path,
                env=env(),
            )  # fmt: skip
            os.close(slave)
            reader.start()
            proc.communicate(timeout=180)
            reader.join(timeout=10)
        finally:
            os.close(master)
    err = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, err
    assert "simulate pid" in err and "period" in err  # the bar was drawn: stderr is a terminal
    release, rs = rows(tmp_path / "tty")
    steps = [r["board_steps"] for r in rs[release + 1 :] if not math.isnan(r["board_steps"])]
    assert len(steps) >= 50 and steps == sorted(steps)  # the board ran the controller
    assert (tmp_path / "tty" / "board_status.csv").is_file()


@pytest.mark.parametrize(
    ("emu_args", "argv", "why"),
    [
        ((), ["--controller", "pid", "--k1", "3", "--k2", "4"], "needs --rig"),
        (("--protocol-version", "1"), ["--controller", "pid", "--k1", "3", "--k2", "4"],
         "cannot run the PID on board"),
        ((), ["--controller", "open"], "no on-board port"),
    ],
)  # fmt: skip
def test_on_board_refusals_are_one_line(tmp_path: Path, emu_args, argv, why) -> None:
    with Emulator(*emu_args) as emu:
        rig = ["--rig", emu.path] if emu_args or argv[1] == "open" else []
        r = twin("simulate", *rig, "--on-board", *argv, "--no-rrd", "--out", "x", cwd=tmp_path)
    assert r.returncode == 2 and why in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2 and "Traceback" not in r.stderr


class Stalling:
    """The board's controller, its host loop stalling for ``stall_s`` at period ``at`` (no
    CTRL_REF meanwhile)."""

    def __init__(self, inner, at: int, stall_s: float) -> None:
        self.inner, self.at, self.stall_s, self.k = inner, at, stall_s, 0
        self.dt = inner.dt
        self.start, self.signals = inner.start, inner.signals
        self.send_reference, self.stop = inner.send_reference, inner.stop

    def command(self, m):
        self.k += 1
        if self.k == self.at:
            time.sleep(self.stall_s)
        return self.inner.command(m)


def robust_smc(reference_model: bool = True) -> object:
    """The default (robust) SMC on the first-order model of test_rig_support's plant."""
    from controllers.impedance import ImpedanceSpec
    from controllers.smc import SmcController, SmcParams

    a = math.exp(-0.02 / 0.15)
    m = ArxModel(A=[a], B=[(1 - a) * math.radians(0.5) / 1e3], dt=0.02, residual_bound=2e-4)
    params = SmcParams(p_max_pa=40e3, reference_model=reference_model)
    return SmcController(m, ImpedanceSpec(1.0, 20.0, 500.0), params)


def run_on_board(emu: Emulator, stall: tuple[int, float] | None = None, ctrl=None) -> str:
    """A deactuation on board (in this process; the PID unless ``ctrl``); returns the one-line
    error it ended with."""
    pid = ctrl or PidController(PidParams(dt=0.02, k1=3.0, k2=4.0, gain_pa_per_rad_s=3e3 / DEG,
                                          p_max_pa=60e3))  # fmt: skip
    plant = RigPlant(emu.path, max_missing=100)
    spec = DeactuationSpec(chamber=0, actuation_pressure_pa=30e3, settle_s=0.3, duration_s=6.0)
    try:
        board = plant.controller_on_board(pid, 0, opposite=True)
        played = board if stall is None else Stalling(board, *stall)
        with pytest.raises((PlantError, RigError)) as ei:
            run_deactuation(plant, pid, spec, board=played)
        assert board.steps >= 15  # it ended while the board ran the controller
        s = plant.driver.latest()
        assert s is not None and s.valves == (3,) * 6  # the board exhausted all valves
        return str(ei.value)
    finally:
        plant.close()


@pytest.mark.parametrize("which", ["pid", "robust smc"])
def test_sensor_link_loss_ends_an_on_board_run(which: str) -> None:
    ctrl = robust_smc() if which == "robust smc" else None
    # 5 s after the emulator boots: after a loaded host's handshake and reset (2.5 s was not:
    # the link was gone before the board's first step), inside the 6 s on-board run
    with Emulator("--sensor-stop-after-s", "5.0", "--pressure-sensors", "all") as emu:
        err = run_on_board(emu, ctrl=ctrl)
    assert "orientation sensor link lost" in err and "\n" not in err


def test_board_without_the_options_capability_gets_the_legacy_image() -> None:
    """A v2 board of firmware 0.1 (CAPS without CAP_SMC_OPTIONS) holds the 132-byte image only:
    the default SMC (reference model) is refused in one line naming the firmware, an SMC without
    the options is uploaded as the 132-byte image and the (virtual) board runs it."""
    import dataclasses

    from twin.rig.protocol import codec
    from twin.rig.protocol.image import smc_image

    with Emulator("--pressure-sensors", "all") as emu:
        plant = RigPlant(emu.path, max_missing=100)
        try:
            assert plant.info.capabilities & codec.CAP_SMC_OPTIONS  # the current firmware
            plant.info = dataclasses.replace(plant.info, capabilities=codec.CAP_SMC | codec.CAP_PID)
            with pytest.raises(RigError, match=r"firmware 0\.2") as ei:
                plant.controller_on_board(robust_smc(), 0, opposite=True)
            assert "\n" not in str(ei.value)
            steps_only = robust_smc(reference_model=False)
            board = plant.controller_on_board(steps_only, 0, opposite=True)
            assert len(board.image) == 132 and board.image == smc_image(steps_only)[:132]
            spec = DeactuationSpec(chamber=0, actuation_pressure_pa=20e3, settle_s=0.3,
                                   duration_s=1.0)  # fmt: skip
            run_deactuation(plant, steps_only, spec, board=board)
            assert board.steps >= 30 and board.missing_status <= 5
        finally:
            plant.close()


def test_watchdog_trips_when_the_host_stalls_in_on_board_mode() -> None:
    with Emulator("--watchdog-ms", "100", "--pressure-sensors", "all") as emu:
        err = run_on_board(emu, stall=(20, 0.5))
    assert "watchdog" in err and "\n" not in err
