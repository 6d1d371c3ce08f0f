"""Excitation schedules for identification: data only (no physics), one value per control period.

``cycle`` is the paper's inflate-hold-deflate experiment (Khan and Li 2024, section 4.2) as valve
states of one chamber; ``prbs`` and ``steps`` are persistently exciting pressure setpoints
[Pa gauge]. The paper's cycle is weak excitation (it repeats one step response shape), so prefer
PRBS or steps when coefficients, not only a good-looking fit, matter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twin.ident.data import IdentificationError
from twin.plant import N_CHAMBERS, Command, ValveState

KINDS = ("cycle", "prbs", "steps")
# Feedback taps of maximal-length LFSRs (Fibonacci form), register length -> taps (1-based).
_LFSR_TAPS = {
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 11, 10, 4),
}


@dataclass(frozen=True)
class Schedule:
    """Per-control-period excitation of one chamber; the other chambers are exhausted (cycle) or
    set to 0 Pa (pressure kinds).

    ``values`` holds ValveState ints for ``kind == "cycle"`` and pressure setpoints [Pa gauge]
    otherwise. ``cycle_starts`` are the period indices where cycles begin (whole-cycle hold-out).
    """

    dt: float  # control period [s]
    kind: str
    chamber: int
    values: np.ndarray  # (T,)
    cycle_starts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    meta: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.values.size)

    @property
    def duration_s(self) -> float:
        return len(self) * self.dt

    def command(self, k: int) -> Command:
        """The plant command for control period ``k``."""
        if self.kind == "cycle":
            states = [int(ValveState.EXHAUST)] * N_CHAMBERS
            states[self.chamber] = int(self.values[k])
            return Command.valves(states)
        p = np.zeros(N_CHAMBERS)
        p[self.chamber] = float(self.values[k])
        return Command.pressures(p)

    def commands(self) -> list[Command]:
        """One command per control period, in order."""
        return [self.command(k) for k in range(len(self))]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description (without the per-period values)."""
        return {
            "kind": self.kind,
            "dt_s": self.dt,
            "chamber": self.chamber,
            "periods": len(self),
            "duration_s": self.duration_s,
            "cycles": int(self.cycle_starts.size),
            **self.meta,
        }


def _steps(duration_s: float, dt: float, what: str) -> int:
    k = round(duration_s / dt)
    if k < 0 or abs(k * dt - duration_s) > 1e-9 * max(1.0, duration_s):
        raise IdentificationError(
            f"{what} = {duration_s!r} s is not a non-negative multiple of dt = {dt!r} s"
        )
    return int(k)


def _check_common(dt: float, chamber: int) -> None:
    if not dt > 0:
        raise IdentificationError(f"dt = {dt!r} s; allowed: > 0")
    if not 0 <= chamber < N_CHAMBERS:
        raise IdentificationError(f"chamber = {chamber!r}; allowed: 0..{N_CHAMBERS - 1}")


def cycle_schedule(
    cycles: int = 10,
    dt: float = 0.02,
    chamber: int = 0,
    inflate_s: float = 0.4,
    hold_s: float = 0.6,
    exhaust_s: float = 1.0,
) -> Schedule:
    """``cycles`` repetitions of inflate (1) / hold (2) / exhaust (3) of ``chamber``; the default
    durations give the paper's 2 s period (100 control periods at dt = 0.02 s)."""
    _check_common(dt, chamber)
    if int(cycles) != cycles or cycles < 1:
        raise IdentificationError(f"cycles = {cycles!r}; allowed: integer >= 1")
    ki = _steps(inflate_s, dt, "inflate time")
    kh = _steps(hold_s, dt, "hold time")
    ke = _steps(exhaust_s, dt, "exhaust time")
    if ki == 0 or ki + kh + ke == 0:
        raise IdentificationError("a cycle needs an inflate time of at least one control period")
    one = np.concatenate(
        (
            np.full(ki, int(ValveState.INFLATE)),
            np.full(kh, int(ValveState.HOLD)),
            np.full(ke, int(ValveState.EXHAUST)),
        )
    ).astype(np.int8)
    period = one.size
    return Schedule(
        dt,
        "cycle",
        chamber,
        np.tile(one, int(cycles)),
        np.arange(int(cycles)) * period,
        {
            "period_s": period * dt,
            "period_samples": period,
            "inflate_s": ki * dt,
            "hold_s": kh * dt,
            "exhaust_s": ke * dt,
        },
    )


def mls(bits: int) -> np.ndarray:
    """One period (2^bits - 1 chips) of a maximal-length binary sequence, values 0/1."""
    if bits not in _LFSR_TAPS:
        raise IdentificationError(
            f"PRBS register length = {bits!r}; allowed: {min(_LFSR_TAPS)}..{max(_LFSR_TAPS)}"
        )
    taps = _LFSR_TAPS[bits]
    state = [1] * bits
    out = np.empty(2**bits - 1, dtype=np.int8)
    for k in range(out.size):
        out[k] = state[-1]
        fb = 0
        for t in taps:
            fb ^= state[t - 1]
        state = [fb, *state[:-1]]
    return out


def prbs_schedule(
    duration_s: float = 20.0,
    dt: float = 0.02,
    chamber: int = 0,
    p_max_pa: float = 40e3,
    low_pa: float | None = None,
    high_pa: float | None = None,
    chip_s: float = 0.1,
    bits: int = 9,
) -> Schedule:
    """A maximal-length PRBS between ``low_pa`` and ``high_pa`` (defaults 20 % and 80 % of
    ``p_max_pa``, bounded to [0, p_max]) switching at most every ``chip_s`` [s], repeated to
    ``duration_s`` [s]. Choose ``chip_s`` near the plant's fastest time constant of interest."""
    _check_common(dt, chamber)
    if not p_max_pa > 0:
        raise IdentificationError(f"p_max = {p_max_pa!r} Pa; allowed: > 0")
    lo = 0.2 * p_max_pa if low_pa is None else float(low_pa)
    hi = 0.8 * p_max_pa if high_pa is None else float(high_pa)
    if not 0.0 <= lo < hi <= p_max_pa:
        raise IdentificationError(
            f"PRBS levels {lo!r}..{hi!r} Pa; allowed: 0 <= low < high <= p_max = {p_max_pa!r}"
        )
    chip = max(1, _steps(chip_s, dt, "PRBS chip time"))
    total = _steps(duration_s, dt, "PRBS duration")
    seq = np.repeat(mls(bits), chip)
    seq = np.tile(seq, total // seq.size + 1)[:total]
    values = np.where(seq > 0, hi, lo).astype(float)
    meta = {"p_max_pa": p_max_pa, "low_pa": lo, "high_pa": hi, "chip_s": chip * dt, "bits": bits}
    return Schedule(dt, "prbs", chamber, values, np.zeros(0, dtype=int), meta)


def steps_schedule(
    duration_s: float = 20.0,
    dt: float = 0.02,
    chamber: int = 0,
    p_max_pa: float = 40e3,
    levels: int = 8,
    hold_min_s: float = 0.04,
    hold_max_s: float = 0.4,
    seed: int = 0,
) -> Schedule:
    """Random multi-level pressure steps: each step picks one of ``levels`` equally spaced levels
    in [0, p_max] (never the current one) and holds it for a random time in
    [hold_min_s, hold_max_s] [s]. The defaults are the SMC's identification recipe on the twin
    (``twin.experiments.identification.identify_default_model``)."""
    _check_common(dt, chamber)
    if not p_max_pa > 0:
        raise IdentificationError(f"p_max = {p_max_pa!r} Pa; allowed: > 0")
    if int(levels) != levels or levels < 2:
        raise IdentificationError(f"levels = {levels!r}; allowed: integer >= 2")
    k_lo = max(1, _steps(hold_min_s, dt, "minimum hold"))
    k_hi = max(k_lo, _steps(hold_max_s, dt, "maximum hold"))
    total = _steps(duration_s, dt, "steps duration")
    rng = np.random.default_rng(seed)
    grid = np.linspace(0.0, p_max_pa, int(levels))
    values = np.empty(total)
    k, cur = 0, 0
    while k < total:
        cur = (cur + int(rng.integers(1, int(levels)))) % int(levels)
        hold = int(rng.integers(k_lo, k_hi + 1))
        values[k : k + hold] = grid[cur]
        k += hold
    meta = {"p_max_pa": p_max_pa, "levels": int(levels), "seed": int(seed)}
    return Schedule(dt, "steps", chamber, values, np.zeros(0, dtype=int), meta)


def make_schedule(kind: str, **kwargs: Any) -> Schedule:
    """Build a schedule by kind (``cycle``, ``prbs``, ``steps``) with that builder's options."""
    builders = {"cycle": cycle_schedule, "prbs": prbs_schedule, "steps": steps_schedule}
    if kind not in builders:
        raise IdentificationError(f"excitation = {kind!r}; allowed: {', '.join(KINDS)}")
    return builders[kind](**kwargs)
