"""``--on-board``: the controller runs on the board, the host supervises, logs and keeps the
watchdog (docs/rig-protocol.md sec. 8, session v2).

:class:`OnBoardRun` is the rig's ``twin.plant.BoardController``, made by
``RigPlant.controller_on_board`` and played by the episode loop's ``OnBoard`` segment
(``twin.experiments.episode``), so the run, its CSV and its end sequence are those of every rig
run:

- at construction the parameter image of the designed controller is uploaded (CTRL_PARAMS,
  each ACKed; allowed before ARM);
- ``start`` (the release) sends CTRL_START with the released chamber, the opposite-chamber and
  feed flags, u0 and the reference; from then on the plant sends CTRL_REF every period instead
  of pressure setpoints (it feeds the watchdog as they did);
- ``command`` returns the board's own command from the CTRL_STATUS that followed the telemetry
  frame of the sample it is given, and ``signals`` its s, d_hat (PID: sigma, integral), u_cmd,
  the angle it used and its step time; the episode loop logs them into the run's timeseries.csv;
- ``send_reference`` is the next CTRL_REF (the tracking SMC, ``KIND_TRACK``: with the
  feedforward and the target of the board's next step from a shadow TrackingSmc on the host,
  which uses no measurement; the board runs the feedback on its own angle); ``stop`` hands
  the valves back to the host and finishes ``board_status.csv``.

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
from typing import IO, TYPE_CHECKING, Any

from twin.plant import Measurement
from twin.rig import RigError
from twin.rig.protocol import codec
from twin.rig.protocol.image import IMAGE_CHUNK, controller_image

if TYPE_CHECKING:
    from twin.rig.host.plant import RigPlant

NAN = math.nan
PACE_TIMEOUT = 3.0  # periods the host waits for the board's next frame before going on


class OnBoardRun:
    """The designed controller ``inner`` run by the board of ``plant`` (see the module doc)."""

    def __init__(
        self, plant: RigPlant, inner: Any, chamber: int, opposite: bool = True, feed: bool = True
    ) -> None:
        self.plant = plant
        self.dt = float(inner.dt)
        info = plant.info
        self.kind, self.image = controller_image(inner)
        if not info.runs_on_board(self.kind):
            what = {codec.KIND_SMC: "SMC", codec.KIND_TRACK: "tracking SMC"}.get(self.kind, "PID")
            raise RigError(
                f"--on-board: rig at {info.port} (protocol v{info.protocol_version}, capabilities"
                f" 0x{info.capabilities:02X}) cannot run the {what} on board; allowed: a v2"
                " board announcing it in CAPS (flash the current firmware)"
            )
        # the tracking SMC: a shadow of it (stepped with no measurement) gives the feedforward
        # and the target the board's feedback needs, one step ahead in each CTRL_REF
        self._shadow = _shadow_of(inner) if self.kind == codec.KIND_TRACK else None
        self._first: tuple[float, float] | None = None
        smc = self.kind == codec.KIND_SMC
        if smc and not info.capabilities & codec.CAP_SMC_OPTIONS:  # firmware 0.1: 132 bytes
            self.kind, self.image = controller_image(inner, legacy=True)
        if len(self.image) > info.ctrl_image_max:
            raise RigError(f"--on-board: image of {len(self.image)} bytes; the board holds"
                           f" {info.ctrl_image_max}")  # fmt: skip
        self.chamber = int(chamber)
        self.flags = codec.CTRL_OPPOSITE if opposite else 0
        if feed and inner.takes_applied_input:  # declared by every controller
            self.flags |= codec.CTRL_FEED_PRESSURE
        # a board that holds CTRL_REFs by step (CAP_REF_STEP) gets each step's values ahead,
        # so every step uses its own; an older board the next step's, in time or not
        self.indexed = bool(info.capabilities & codec.CAP_REF_STEP)
        if self.indexed:
            self.flags |= codec.CTRL_REF_STEP
        self.late_refs = 0  # board steps that ran on an older step's CTRL_REF (indexed only)
        self._seen = self._sent = 0  # newest board step reported; newest step sent
        self._frame_seq: int | None = None  # the telemetry frame of the sample last commanded
        self._last_ref: codec.CtrlRef | None = None
        self.missing_status = 0
        self.steps = 0
        self._u = 0.0
        self._sig = self._nan_signals()
        self._fh: IO[str] | None = None
        self._csv: Any = None
        self.opposite = bool(opposite)
        self._upload(self.image, force=True)

    def _upload(self, image: bytes, force: bool = False) -> None:
        """CTRL_PARAMS (each ACKed) for ``image`` unless the board holds it already."""
        if image == self.image and not force:
            return
        self.image = image
        drv = self.plant.driver
        for off in range(0, len(image), IMAGE_CHUNK):
            drv.request(codec.CtrlParams(off, image[off : off + IMAGE_CHUNK]))

    @staticmethod
    def _nan_signals() -> dict[str, float]:
        keys = ("board_steps", "board_theta", "board_u_cmd", "board_s", "board_aux",
                "board_step_us")  # fmt: skip
        return dict.fromkeys(keys, NAN)

    def start(self, theta0_rad: float, u0_pa: float, theta_ref_rad: float = 0.0) -> None:
        """CTRL_START: the board resets the controller at the angle it measures now (it uses
        its own, not ``theta0_rad``)."""
        crc = codec.crc16(self.image)
        u_start, track, self._first = float(u0_pa), None, None
        if self._shadow is not None:
            # the first step's feedforward goes in CTRL_START's u0: the board's first step can
            # come before the first CTRL_REF arrives (it steps on the next fresh sample)
            self._shadow.reset(float(theta0_rad), float(u0_pa), float(theta_ref_rad))
            track = self._first = self._shadow_step(float(theta_ref_rad))
            u_start = track[0]
            # the hold set the feedback's K (a softer robot: K / kappa): upload it again
            self._upload(controller_image(self._shadow)[1])
            crc = codec.crc16(self.image)
        start = codec.CtrlStart(self.kind, self.chamber, self.flags, 0, len(self.image), crc,
                                u_start, float(theta_ref_rad))  # fmt: skip
        self.plant.driver.drain_statuses()
        self._seen = self._sent = self.late_refs = 0
        self._last_ref = None
        self.plant.start_on_board(start, None if self.indexed else track)
        if self.indexed:  # the first steps' values at once: the first step may come first
            self._send_indexed(float(theta_ref_rad))
        log = self.plant.log
        if log is not None and self._fh is None:
            self._fh = (log.dir / "board_status.csv").open("w", newline="")
            self._csv = csv.writer(self._fh, lineterminator="\n")
            self._csv.writerow(STATUS_COLUMNS)
        self._u = float(u0_pa)
        self._sig = self._nan_signals()
        self.steps = 0

    def command(self, m: Measurement) -> float:
        """The board's command [Pa] at sample ``m`` (its step after ``m``'s telemetry frame)."""
        self._log_statuses()
        seq = m.extras.get("seq") if m.extras else None
        self._frame_seq = seq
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

    def wait_step(self) -> None:
        """The plant's ``advance`` while the board runs: until the board's next TELEMETRY (of
        its next step), at most ``PACE_TIMEOUT`` periods. The board's clock paces the host, so a
        board (an emulator) slower or faster than the host's clock loses no step; the host's
        deadline grid resumes a period after that frame."""
        drv, clock = self.plant.driver, self.plant.clock
        deadline = time.perf_counter() + PACE_TIMEOUT * self.dt
        while True:
            n = drv.telemetry_count
            s = drv.latest()
            if s is not None and s.seq != self._frame_seq:
                clock.anchor(s.received_s + self.dt)
                return
            left = deadline - time.perf_counter()
            if left <= 0.0 or drv.wait_telemetry(n, left) is None:
                return  # none came: the sample is stale, the reference is sent again

    def _status_after(self, seq: int | None, wait_s: float = 0.015) -> codec.CtrlStatus | None:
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

    def counts(self) -> dict[str, int | bool]:
        """The release's board steps reported, those that ran on an older step's CTRL_REF
        (``late_refs``, CAP_REF_STEP boards only), statuses missing, indexed or not."""
        return {"steps": self._seen, "late_refs": self.late_refs,
                "missing_status": self.missing_status, "ref_step": self.indexed}  # fmt: skip

    def send_reference(self, theta_ref_next_rad: float) -> None:
        """CTRL_REF now: the board's next reference [rad], and the watchdog fed; the tracking
        SMC's with the shadow's next feedforward [Pa] and target [rad] (its next step at
        theta = 0: u_ff and the target use no measurement, e = 0 - target). A CAP_REF_STEP
        board gets every step up to ``REF_SLOTS - 1`` beyond the newest it reported, each with
        its step index (``theta_ref_next_rad`` for all of them), the last one again if none is
        due."""
        if not self.indexed:
            track = None
            if self._first is not None:  # the board's first step: the values CTRL_START began
                track, self._first = self._first, None
            elif self._shadow is not None:
                track = self._shadow_step(float(theta_ref_next_rad))
            self.plant.send_on_board_reference(theta_ref_next_rad, track)
        else:
            self._send_indexed(float(theta_ref_next_rad))

    def _send_indexed(self, theta_ref_next_rad: float) -> None:
        refs = []
        while self._sent < self._seen + codec.REF_SLOTS - 1:  # within the board's ring
            self._sent += 1
            track = None
            if self._first is not None:
                track, self._first = self._first, None
            elif self._shadow is not None:
                track = self._shadow_step(float(theta_ref_next_rad))
            refs.append(codec.CtrlRef(float(theta_ref_next_rad), *(track or (None, None)),
                                      step=self._sent))  # fmt: skip
        if not refs and self._last_ref is not None:
            refs = [self._last_ref]  # nothing new due: the watchdog still wants a command
        self._last_ref = refs[-1]
        self.plant.send_on_board_refs(refs)

    def _shadow_step(self, theta_ref_next_rad: float) -> tuple[float, float]:
        """The shadow's next (u_ff [Pa], target [rad]): stepped at theta = 0, e = -target."""
        assert self._shadow is not None
        self._shadow.step(0.0, theta_ref_next_rad)
        sig = self._shadow.signals()
        return sig["u_ff"], -sig["e"]

    def _log_statuses(self) -> None:
        got = self.plant.driver.drain_statuses()
        c = self.chamber
        for seq, st, p in got:
            self._seen = max(self._seen, int(st.steps))
            if st.ref_step is not None and st.ref_step != st.steps:
                self.late_refs += 1
            if p is None:
                ps = NAN
            else:
                ps = float(p[c]) - (float(p[(c + 3) % 6]) if self.opposite else 0.0)
            if self._csv is None:
                continue
            vals = (st.theta_rad, st.theta_ref_rad, st.u_cmd_pa, st.u_pa, st.s, st.aux, ps)
            rs = "" if st.ref_step is None else st.ref_step
            self._csv.writerow([seq, st.steps, *(f"{v:.9g}" for v in vals), st.step_us, rs])
        if self._fh is not None:
            self._fh.flush()

    def stop(self) -> None:
        """The host takes the valves back (its next command ends the board's controller);
        ``board_status.csv`` finished, the statuses still queued included. Safe to call twice."""
        self.plant.stop_on_board()
        if self._fh is not None:
            self._log_statuses()
            self._fh.close()
            self._fh = self._csv = None


def _shadow_of(inner: Any) -> Any:
    """A fresh TrackingSmc with ``inner``'s model, target and parameters."""
    return type(inner)(inner.model, inner.impedance, inner.params)


# ref_step: the step of the CTRL_REF values the board used (= steps when in time; empty: a
# board without CAP_REF_STEP)
STATUS_COLUMNS = ["seq", "steps", "theta_rad", "theta_ref_rad", "u_cmd_pa", "u_pa", "s", "aux",
                  "p_signed_pa", "step_us", "ref_step"]  # fmt: skip
