"""Input-output data for identification: the container, offsets and the estimation/validation split.

All arrays are SI: time [s], input u [Pa gauge], output y [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class IdentificationError(ValueError):
    """Data or options identification cannot use; the message is one line naming the problem."""


@dataclass
class IdentData:
    """Uniformly sampled SISO data.

    ``cycle_starts`` holds the sample indices where excitation cycles begin (empty when the data has
    no cycles); the hold-out split uses them to keep whole cycles together.
    """

    t: np.ndarray  # (N,) sample times [s]
    u: np.ndarray  # (N,) input [Pa]
    y: np.ndarray  # (N,) output [rad]
    dt: float  # sample time [s]
    cycle_starts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    source: dict[str, Any] = field(default_factory=dict)  # provenance: file, columns, chamber, ...

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float).ravel()
        self.u = np.asarray(self.u, dtype=float).ravel()
        self.y = np.asarray(self.y, dtype=float).ravel()
        self.cycle_starts = np.asarray(self.cycle_starts, dtype=int).ravel()
        if not (self.t.size == self.u.size == self.y.size):
            raise IdentificationError(
                f"t, u, y lengths differ: {self.t.size}, {self.u.size}, {self.y.size}"
            )
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise IdentificationError(f"dt = {self.dt!r} s; allowed: finite and > 0")
        for name in ("u", "y"):
            _check_finite(getattr(self, name), name)

    def __len__(self) -> int:
        return int(self.t.size)

    def segment(self, start: int, stop: int) -> IdentData:
        """Samples [start, stop) as a new data set (cycle starts re-indexed)."""
        cs = self.cycle_starts[(self.cycle_starts >= start) & (self.cycle_starts < stop)] - start
        src = dict(self.source, segment=[int(start), int(stop)])
        return IdentData(
            self.t[start:stop], self.u[start:stop], self.y[start:stop], self.dt, cs, src
        )


def from_arrays(
    t: np.ndarray | None,
    u: np.ndarray,
    y: np.ndarray,
    dt: float | None = None,
    cycle_starts: np.ndarray | None = None,
    source: dict[str, Any] | None = None,
) -> IdentData:
    """Wrap arrays (SI units) as :class:`IdentData`; ``dt`` [s] defaults to the median time step."""
    u = np.asarray(u, dtype=float).ravel()
    if t is None:
        if dt is None:
            raise IdentificationError("need either the sample times t or the sample time dt")
        t = np.arange(u.size) * dt
    t = np.asarray(t, dtype=float).ravel()
    if dt is None:
        if t.size < 2:
            raise IdentificationError(f"only {t.size} samples; cannot infer the sample time")
        dt = float(np.median(np.diff(t)))
    return IdentData(
        t,
        u,
        y,
        float(dt),
        np.zeros(0, dtype=int) if cycle_starts is None else cycle_starts,
        dict(source or {}),
    )


def _check_finite(x: np.ndarray, name: str) -> None:
    bad = ~np.isfinite(x)
    if bad.any():
        raise IdentificationError(
            f"{name} has {int(bad.sum())} non-finite values (first at sample {int(np.argmax(bad))})"
        )


Offset = str | float | tuple[float, float] | None
# "At rest": the output moves less than this share of its whole range before the input moves.
REST_TOLERANCE = 0.05


def operating_point(
    data: IdentData, offset: Offset = "initial", max_rest: int = 50
) -> tuple[float, float]:
    """The operating point (y_offset [rad], u_offset [Pa]) to subtract before fitting.

    ``"initial"``: mean of the samples before the input first moves (at most ``max_rest``), i.e. the
    rest state a cycle starts from; ``"mean"``: means of the whole record; ``None`` or ``"none"``:
    zero; a pair ``(y_offset, u_offset)``: taken as given.
    """
    if offset is None or (isinstance(offset, str) and offset == "none"):
        return 0.0, 0.0
    if isinstance(offset, tuple):
        return float(offset[0]), float(offset[1])
    if offset == "mean":
        return float(np.mean(data.y)), float(np.mean(data.u))
    if offset == "initial":
        u = data.u
        tol = 1e-9 * max(float(np.ptp(u)), 1e-300)
        moved = np.abs(u - u[0]) > tol
        first = int(np.argmax(moved)) if moved.any() else u.size
        k = max(1, min(first, max_rest, u.size))
        y0 = data.y[:k]
        # before the input first moves the output must be still; the sample at which the input
        # moved is not judged: a measured input (a chamber pressure) already carries part of the
        # step taken during the period before it, and so may the output
        still = data.y[: min(first, max_rest)]
        moved_y = float(np.ptp(still))
        if moved_y > REST_TOLERANCE * max(float(np.ptp(data.y)), 1e-300):
            raise IdentificationError(
                f"offset 'initial': the log does not start at rest (the output moves by"
                f" {moved_y:.3g} before the input's first change at sample {first});"
                " allowed: a log that starts at rest, or an explicit --offset mean or none"
            )
        return float(np.mean(y0)), float(np.mean(u[:k]))
    raise IdentificationError(
        f"offset = {offset!r}; allowed: 'initial', 'mean', 'none' or a (y_offset, u_offset) pair"
    )


def split_index(data: IdentData, validation_fraction: float) -> int:
    """First validation sample: the last ``validation_fraction`` of the data held out.

    With two or more cycles the split falls on the cycle start closest to the requested fraction,
    keeping at least one cycle on each side; otherwise on the sample index.
    """
    if not 0.0 < validation_fraction < 1.0:
        raise IdentificationError(
            f"validation fraction = {validation_fraction!r}; allowed: 0 < fraction < 1"
        )
    N = len(data)
    starts = data.cycle_starts
    if starts.size >= 2:
        n_cycles = starts.size
        n_val = min(max(1, round(validation_fraction * n_cycles)), n_cycles - 1)
        return int(starts[n_cycles - n_val])
    return round(N * (1.0 - validation_fraction))


def split(data: IdentData, validation_fraction: float) -> tuple[IdentData, IdentData]:
    """(estimation, validation) data, split by :func:`split_index`."""
    k = split_index(data, validation_fraction)
    return data.segment(0, k), data.segment(k, len(data))
