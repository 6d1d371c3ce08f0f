"""``--on-board``: the controller runs on the board, the host supervises, logs and keeps the
watchdog (docs/rig-protocol.md sec. 8, session v2).

``OnBoardController`` stands in for the host's controller inside the ordinary episode loop
(``twin.experiments.episode.run_episode``), so the run, its CSV and its end sequence are those
of every rig run:

- at construction the parameter image of the designed controller is uploaded (CTRL_PARAMS,
  each ACKed; allowed before ARM);
- ``reset`` (the release) sends CTRL_START with the released chamber, the opposite-chamber and
  feed flags, u0 and the reference, and switches the :class:`~twin.rig.host.plant.RigPlant` to send
  CTRL_REF every period instead of pressure setpoints (it feeds the watchdog as they did);
- ``step`` returns the board's own command from the CTRL_STATUS that followed the telemetry
  frame of the current sample, and ``signals`` its s, d_hat (PID: sigma, integral), u_cmd, the
  angle it used and its step time; the episode loop logs them into the run's timeseries.csv.

The first sample after the release precedes the board's first step: its row holds u0 (the board
keeps the last setpoints until its first step) and NaN signals. A status that does not arrive
(lost frame) repeats the last command and counts in ``missing_status``. Every CTRL_STATUS
received, also those of periods whose row repeats a held sample, goes to ``board_status.csv``
in the run folder (with the signed pressure of the same tick), the board's complete step log.
"""

from __future__ import annotations

import csv
import math
import time
from typing import IO, Any

from twin.rig import RigError
from twin.rig.protocol import codec
from twin.rig.protocol.image import IMAGE_CHUNK, controller_image

NAN = math.nan


def rig_plant_of(plant: Any) -> Any:
    """The RigPlant behind ``plant`` (itself, or the one a live view wraps)."""
    from twin.rig.host.plant import RigPlant

    inner = plant if isinstance(plant, RigPlant) else getattr(plant, "plant", None)
    if not isinstance(inner, RigPlant):
        raise RigError("--on-board: allowed only with --rig PORT (the board runs the controller)")
    return inner


class OnBoardController:
    """The designed controller ``inner`` run by the board of ``plant`` (see the module doc)."""

    takes_applied_input = False  # the board feeds the measured pressure itself (CTRL_START flag)

    def __init__(
        self, inner: Any, plant: Any, chamber: int, opposite: bool = True, feed: bool = True
    ) -> None:
        self.inner = inner
        self.plant = rig_plant_of(plant)
        self.dt = inner.dt
        self.input_delay = getattr(inner, "input_delay", 0)
        info = self.plant.info
        self.kind, self.image = controller_image(inner)
        if not info.runs_on_board(self.kind):
            what = "SMC" if self.kind == codec.KIND_SMC else "PID"
            raise RigError(
                f"--on-board: rig at {info.port} (protocol v{info.protocol_version}, capabilities"
                f" 0x{info.capabilities:02X}) cannot run the {what} on board; allowed: a v2"
                " board announcing it in CAPS (flash the current firmware)"
            )
        if not info.capabilities & codec.CAP_SMC_OPTIONS:  # firmware 0.1: the 132-byte image
            self.kind, self.image = controller_image(inner, legacy=True)
        if len(self.image) > info.ctrl_image_max:
            raise RigError(f"--on-board: image of {len(self.image)} bytes; the board holds"
                           f" {info.ctrl_image_max}")  # fmt: skip
        self.chamber = int(chamber)
        self.flags = codec.CTRL_OPPOSITE if opposite else 0
        if feed and getattr(inner, "takes_applied_input", False):
            self.flags |= codec.CTRL_FEED_PRESSURE
        self.missing_status = 0
        self.steps = 0
        self._u = 0.0
        self._sig = self._nan_signals()
        self._fh: IO[str] | None = None
        self._csv: Any = None
        self.opposite = bool(opposite)
        drv = self.plant.driver
        for off in range(0, len(self.image), IMAGE_CHUNK):
            drv.request(codec.CtrlParams(off, self.image[off : off + IMAGE_CHUNK]))

    @staticmethod
    def _nan_signals() -> dict[str, float]:
        keys = ("board_steps", "board_theta", "board_u_cmd", "board_s", "board_aux",
                "board_step_us")  # fmt: skip
        return dict.fromkeys(keys, NAN)

    def reset(
        self, theta0_rad: float, u0_pa: float = 0.0, theta_ref_rad: float | None = None
    ) -> None:
        """CTRL_START: the board resets the controller at the angle it measures now."""
        ref = 0.0 if theta_ref_rad is None else float(theta_ref_rad)
        crc = codec.crc16(self.image)
        start = codec.CtrlStart(self.kind, self.chamber, self.flags, 0, len(self.image), crc,
                                float(u0_pa), ref)  # fmt: skip
        self.plant.driver.drain_statuses()
        self.plant.start_on_board(start)
        log = getattr(self.plant, "log", None)
        if log is not None and self._fh is None:
            self._fh = (log.dir / "board_status.csv").open("w", newline="")
            self._csv = csv.writer(self._fh)
            self._csv.writerow(STATUS_COLUMNS)
        self._u = float(u0_pa)
        self._sig = self._nan_signals()
        self.steps = 0

    def step(
        self, theta_rad: float, theta_ref_next_rad: float, u_applied_prev: float | None = None
    ) -> float:
        """The board's command [Pa] at the current sample; ``theta_ref_next_rad`` goes to the
        board with the next CTRL_REF."""
        self.plant.onboard_ref = float(theta_ref_next_rad)
        m = self.plant.read()
        self._log_statuses()
        seq = m.extras.get("seq") if m.extras else None
        status = self._status_after(seq)
        if status is None:
            if self.steps:
                self.missing_status += 1
            self._sig = {**self._sig, "board_steps": NAN}
            return self._u
        self.steps = status.steps
        self._u = float(status.u_pa)
        self._sig = {
            "board_steps": float(status.steps),
            "board_theta": float(status.theta_rad),
            "board_u_cmd": float(status.u_cmd_pa),
            "board_s": float(status.s),
            "board_aux": float(status.aux),
            "board_step_us": float(status.step_us),
        }
        return self._u

    def _status_after(self, seq: int | None, wait_s: float = 0.004) -> codec.CtrlStatus | None:
        """The CTRL_STATUS the board sent right after telemetry frame ``seq`` (seq + 1)."""
        if seq is None:
            return None
        want = (int(seq) + 1) & 0xFFFF
        deadline = time.perf_counter() + wait_s
        while True:
            got = self.plant.driver.latest_status()
            if got is not None and got[0] == want:
                return got[1]
            if time.perf_counter() >= deadline:
                return None
            time.sleep(0.0005)

    def signals(self) -> dict[str, float]:
        return dict(self._sig)

    def _log_statuses(self) -> None:
        got = self.plant.driver.drain_statuses()
        if self._csv is None or self._fh is None:
            return
        c = self.chamber
        for seq, st, p in got:
            if p is None:
                ps = NAN
            else:
                ps = float(p[c]) - (float(p[(c + 3) % 6]) if self.opposite else 0.0)
            vals = (st.theta_rad, st.theta_ref_rad, st.u_cmd_pa, st.u_pa, st.s, st.aux, ps)
            self._csv.writerow([seq, st.steps, *(f"{v:.9g}" for v in vals), st.step_us])
        self._fh.flush()

    def close(self) -> None:
        """Finish ``board_status.csv`` (the statuses still queued included)."""
        if self._fh is not None:
            self._log_statuses()
            self._fh.close()
            self._fh = self._csv = None


STATUS_COLUMNS = ["seq", "steps", "theta_rad", "theta_ref_rad", "u_cmd_pa", "u_pa", "s", "aux",
                  "p_signed_pa", "step_us"]  # fmt: skip


def on_board(ctrl: Any, plant: Any, chamber: int, opposite: bool, feed: bool = True) -> Any:
    """``ctrl`` wrapped to run on the board of ``plant`` (a one-line RigError when it cannot)."""
    return OnBoardController(ctrl, plant, chamber, opposite, feed)
