"""The one plant interface implemented by the MuJoCo twin and by the serial rig.

In the spirit of ros2_control's hardware interface: ``write()`` a command, ``advance()`` one
control period (the twin steps physics, the rig waits for the next absolute deadline), ``read()``
the measurement. SI units throughout: seconds, radians, pascals (gauge).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

N_CHAMBERS = 6
# Longest run a command accepts [control samples]: 5.5 h at 20 ms, far beyond any experiment,
# checked up front so a typo in a duration fails in one line rather than in the allocator.
MAX_SAMPLES = 1_000_000
CHAMBER_SPACING_RAD = 2.0 * math.pi / N_CHAMBERS


class ValveState(enum.IntEnum):
    """3/3 valve positions, numbered as in the paper (section 4.1.2)."""

    INFLATE = 1  # chamber connected to the pump supply
    HOLD = 2  # chamber sealed
    EXHAUST = 3  # chamber vented to atmosphere


_VALID_STATES = frozenset(int(s) for s in ValveState)


class CommandMode(enum.Enum):
    VALVES = "valves"  # a ValveState per chamber
    PRESSURE = "pressure"  # a gauge pressure setpoint per chamber [Pa], inner valve regulator


class PlantError(RuntimeError):
    """A plant that cannot carry out what was asked (fault, lost link, ...)."""


@dataclass(frozen=True)
class Command:
    """What the plant is asked to do for the next control period."""

    mode: CommandMode
    values: np.ndarray  # (n_chambers,) ValveState ints or pressure setpoints [Pa gauge]

    @classmethod
    def valves(cls, states: list[int] | np.ndarray) -> Command:
        v = np.asarray(states, dtype=np.int8)
        if v.shape != (N_CHAMBERS,) or not _VALID_STATES.issuperset(v.tolist()):
            raise ValueError(
                f"valve states = {np.asarray(states).tolist()}; allowed: {N_CHAMBERS} values in"
                " {1 inflate, 2 hold, 3 exhaust}"
            )
        return cls(CommandMode.VALVES, v)

    @classmethod
    def pressures(cls, setpoints_pa: list[float] | np.ndarray) -> Command:
        p = np.asarray(setpoints_pa, dtype=float)
        if p.shape != (N_CHAMBERS,) or not math.isfinite(float(p.sum())):
            raise ValueError(
                f"pressure setpoints = {np.asarray(setpoints_pa).tolist()} Pa; allowed:"
                f" {N_CHAMBERS} finite values"
            )
        return cls(CommandMode.PRESSURE, p)

    @classmethod
    def exhaust_all(cls) -> Command:
        return cls.valves([ValveState.EXHAUST] * N_CHAMBERS)


@dataclass(frozen=True)
class Measurement:
    """One sample from the plant, stamped on the plant's clock [s since reset]."""

    t_s: float  # time of the sample [s]
    angle_rad: float  # bending angle of the top surface relative to horizontal, >= 0 [rad]
    direction_rad: float  # azimuth the top tilts toward, in [-pi, pi) [rad]
    pressure_pa: np.ndarray  # (6,) chamber gauge pressures [Pa]; NaN where not measured
    valve_state: np.ndarray  # (6,) ValveState actually applied
    fresh: bool = True  # False: the sensor sample was missing and the last one is held
    sample_age_s: float = 0.0  # age of the orientation sample when it was read [s]
    faults: int = 0  # plant-specific fault bit flags (0 = none)
    extras: dict = field(default_factory=dict)  # e.g. gyro, accelerometer, quaternion

    def signed_angle_rad(self, chamber: int) -> float:
        """Angle projected on the bending plane of ``chamber``: positive when bent away from it.

        Inflating chamber i (at azimuth 60 deg * i) bends the top toward azimuth 60 deg * i + 180.
        """
        away = chamber * CHAMBER_SPACING_RAD + math.pi
        return self.angle_rad * math.cos(self.direction_rad - away)


def plate_normals(angle_rad: Any, direction_rad: Any) -> np.ndarray:
    """(T, 3) unit normals of the top plate tilted by ``angle`` toward azimuth ``direction``.

    Convention of ``Measurement.angle_rad`` and ``direction_rad`` (tilt, then its azimuth).
    """
    a, d = np.asarray(angle_rad, float), np.asarray(direction_rad, float)
    return np.stack([np.sin(a) * np.cos(d), np.sin(a) * np.sin(d), np.cos(a)], axis=-1)


@dataclass(frozen=True)
class InitialState:
    """State to reset to: chambers held at gauge pressures [Pa], settled for ``settle_s`` [s]."""

    held_pressure_pa: tuple[float, ...] = (0.0,) * N_CHAMBERS
    settle_s: float = 1.5

    @classmethod
    def chamber_held(cls, chamber: int, pressure_pa: float, settle_s: float = 1.5) -> InitialState:
        if not 0 <= chamber < N_CHAMBERS:
            raise ValueError(f"chamber = {chamber}; allowed: 0..{N_CHAMBERS - 1}")
        p = [0.0] * N_CHAMBERS
        p[chamber] = float(pressure_pa)
        return cls(tuple(p), settle_s)


@runtime_checkable
class Plant(Protocol):
    """What every plant (twin, rig) offers.

    Capabilities are declared, never guessed from what an object happens to have:
    ``regulates_pressure`` (pressure setpoints are realised by the plant's own valve regulator),
    ``has_pressure_sensors`` (``Measurement.pressure_pa`` is measured, not NaN) and
    ``reports_body_poses`` (the plant offers ``body_poses() -> (positions (nb, 3) [m],
    orientations (nb, 4) wxyz)`` of its moving bodies, for 3D recordings).
    """

    control_period_s: float  # Ts [s]
    n_chambers: int
    regulates_pressure: bool
    has_pressure_sensors: bool
    reports_body_poses: bool

    def reset(self, initial: InitialState) -> Measurement:
        """Bring the plant to ``initial`` and return the first measurement (t = 0)."""
        ...

    def write(self, command: Command) -> None:
        """Apply ``command`` from now on."""
        ...

    def advance(self) -> None:
        """Let one control period pass."""
        ...

    def read(self) -> Measurement:
        """The newest measurement."""
        ...

    def close(self) -> None:
        """Leave the plant safe (all valves exhausted) and release resources."""
        ...


@runtime_checkable
class BoardController(Protocol):
    """A controller that runs on the plant's own board for one release, the host supervising.

    Made by a plant that declares the capability (``OnBoardPlant.controller_on_board``, the rig
    with protocol v2); played by the episode loop's ``OnBoard`` segment. Each period the loop
    takes the board's ``command`` at the current sample (and its ``signals``), then sends the
    next reference with ``send_reference``, which also feeds the board's watchdog; the loop
    writes no command of its own meanwhile.
    """

    dt: float  # the board controller's period [s] (the plant's control period)

    def start(self, theta0_rad: float, u0_pa: float, theta_ref_rad: float = 0.0) -> None:
        """Start the board's controller now (signed angle [rad], held input u0 [Pa])."""
        ...

    def command(self, m: Measurement) -> float:
        """The board's signed command [Pa] at sample ``m`` (the last one again if none came)."""
        ...

    def signals(self) -> dict[str, float]:
        """The board's own signals of its last step (for the run's CSV)."""
        ...

    def send_reference(self, theta_ref_next_rad: float) -> None:
        """The reference [rad] for the board's next step, sent now."""
        ...

    def stop(self) -> None:
        """The release is over: the host takes the valves back (its next write), logs flushed."""
        ...


@runtime_checkable
class OnBoardPlant(Protocol):
    """The capability of a plant whose board can run the controller (declared by the class)."""

    def controller_on_board(
        self, controller: Any, chamber: int, *, opposite: bool = True, feed: bool = True
    ) -> BoardController:
        """``controller`` packed and uploaded to the board, for a release in ``chamber``'s
        plane (``opposite``: u < 0 inflates the opposite chamber; ``feed``: the board feeds the
        measured pressure to a controller that takes it). A one-line ``PlantError`` when the
        board cannot run it."""
        ...
