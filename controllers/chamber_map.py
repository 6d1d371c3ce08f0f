"""Map a signed pressure command [Pa] onto the six chamber pressures, and back.

The controllers compute one signed input u [Pa] along the bending plane of the released
chamber ``chamber`` (positive angle = bent away from that chamber, i.e. the way inflating it bends
the top). ``u >= 0`` inflates ``chamber`` to ``u``; ``u < 0`` inflates the opposite chamber
``(chamber + n_chambers / 2) % n_chambers`` to ``-u`` when ``opposite`` is allowed, and
commands nothing otherwise. Every other chamber gets 0 Pa (exhaust).

Controllers must know which range they can really command: ``ChamberMap.command_limits(p_max)``
gives [-p_max, p_max] with the opposite chamber and [0, p_max] without it.
Imports numpy and the standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.base import ParameterError, check_range, command_limits


@dataclass(frozen=True)
class ChamberMap:
    """Signed command <-> chamber pressures for the bending plane of ``chamber``."""

    chamber: int  # the released chamber, 0..n_chambers-1 [-]
    opposite: bool = True  # negative commands go to the opposite chamber [-]
    n_chambers: int = 6  # chambers around the axis, even [-]

    def __post_init__(self) -> None:
        if int(self.n_chambers) != self.n_chambers or self.n_chambers < 2 or self.n_chambers % 2:
            raise ParameterError(f"n_chambers = {self.n_chambers!r}; allowed: an even integer >= 2")
        if int(self.chamber) != self.chamber or not 0 <= self.chamber < self.n_chambers:
            raise ParameterError(
                f"chamber = {self.chamber!r}; allowed: integer 0..{self.n_chambers - 1}"
            )

    @property
    def opposite_chamber(self) -> int:
        """The chamber across the axis from ``chamber``."""
        return (int(self.chamber) + int(self.n_chambers) // 2) % int(self.n_chambers)

    def command_limits(self, p_max_pa: float) -> tuple[float, float]:
        """Range [Pa] of the signed command this map can realise with supply limit ``p_max_pa``."""
        p = check_range("p_max_pa", p_max_pa, 0.0, math.inf, "Pa", lo_open=True)
        return command_limits(p, self.opposite)

    def pressures(self, u_pa: float) -> np.ndarray:
        """Chamber gauge pressures (n_chambers,) [Pa] for the signed command ``u_pa`` [Pa]."""
        u = float(u_pa)
        if not math.isfinite(u):
            raise ParameterError(f"u_pa = {u!r} Pa; allowed: finite")
        p = np.zeros(int(self.n_chambers))
        if u >= 0.0:
            p[self.chamber] = u
        elif self.opposite:
            p[self.opposite_chamber] = -u
        return p

    def signed_input(self, pressures: np.ndarray) -> float:
        """The signed input [Pa] that chamber pressures (n_chambers,) [Pa] realise.

        ``p[chamber] - p[opposite]`` with the opposite chamber, ``p[chamber]`` without it, so that
        ``signed_input(pressures(u)) == u`` (respectively ``max(u, 0)``).
        """
        p = np.asarray(pressures, dtype=float)
        if p.shape != (self.n_chambers,):
            raise ParameterError(f"pressures shape = {p.shape}; allowed: ({self.n_chambers},)")
        idx = [self.chamber, self.opposite_chamber] if self.opposite else [self.chamber]
        if not np.all(np.isfinite(p[idx])):
            raise ParameterError(f"pressures[{idx}] = {p[idx].tolist()} Pa; allowed: finite")
        u = float(p[self.chamber])
        if self.opposite:
            u -= float(p[self.opposite_chamber])
        return u
