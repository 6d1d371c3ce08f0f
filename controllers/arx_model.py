"""The discrete ARX model shared by identification (producer) and controllers (consumer).

Paper form (Khan and Li 2024, eq. 2), in deviation variables y = theta - y_offset, v = u - u_offset:

    y(k+1) = sum_{i=0}^{n-1} A[i] * y(k-i) + sum_{j=0}^{m-1} B[j] * v(k-delay-j) + d(k)

MATLAB's ``arx`` orders are [na nb nk] = [n, m, delay + 1].
Units are those named in ``y_unit`` / ``u_unit`` (softtwin writes SI: rad and Pa).
This module imports numpy and the standard library only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_NAME = "softtwin-arx"
FORMAT_VERSION = 1


class ArxModelError(ValueError):
    """A model file or model parameters that cannot be used."""


@dataclass(frozen=True)
class ArxModel:
    """A single-input single-output discrete ARX model that carries its sample time ``dt`` [s]."""

    A: np.ndarray  # (n,) output coefficients A_0..A_{n-1} [-]
    B: np.ndarray  # (m,) input coefficients B_0..B_{m-1} [y_unit / u_unit]
    dt: float  # sample time [s]
    delay: int = 0  # extra input delay [samples]; MATLAB nk = delay + 1
    y_offset: float = 0.0  # operating point of the output [y_unit]
    u_offset: float = 0.0  # operating point of the input [u_unit]
    y_unit: str = "rad"
    u_unit: str = "Pa"
    A_std: np.ndarray | None = None  # (n,) one-sigma standard deviations of A
    B_std: np.ndarray | None = None  # (m,) one-sigma standard deviations of B
    noise_std: float | None = None  # one-step residual standard deviation [y_unit]
    residual_bound: float | None = None  # max |one-step residual| on estimation data [y_unit]
    meta: dict[str, Any] = field(default_factory=dict)  # fit report, provenance, ...

    def __post_init__(self) -> None:
        A = np.atleast_1d(np.asarray(self.A, dtype=float))
        B = np.atleast_1d(np.asarray(self.B, dtype=float))
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        if A.ndim != 1 or A.size < 1:
            raise ArxModelError(f"A must be a 1-D array with n >= 1 entries, got shape {A.shape}")
        if B.ndim != 1 or B.size < 1:
            raise ArxModelError(f"B must be a 1-D array with m >= 1 entries, got shape {B.shape}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            raise ArxModelError("A and B must be finite")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ArxModelError(f"dt = {self.dt!r} s; allowed: finite and > 0")
        if int(self.delay) != self.delay or self.delay < 0:
            raise ArxModelError(f"delay = {self.delay!r} samples; allowed: integer >= 0")
        for name in ("A_std", "B_std"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, np.atleast_1d(np.asarray(v, dtype=float)))

    @property
    def n(self) -> int:
        return int(self.A.size)

    @property
    def m(self) -> int:
        return int(self.B.size)

    @property
    def matlab_orders(self) -> tuple[int, int, int]:
        """[na nb nk] as MATLAB's ``arx`` names them."""
        return self.n, self.m, int(self.delay) + 1

    def poles(self) -> np.ndarray:
        """Roots of z^n - A_0 z^{n-1} - ... - A_{n-1} (complex array)."""
        return np.roots(np.concatenate(([1.0], -self.A)))

    def is_stable(self) -> bool:
        return bool(np.all(np.abs(self.poles()) < 1.0))

    def dc_gain(self) -> float:
        """Static gain [y_unit / u_unit]; inf for a pole at z = 1."""
        den = 1.0 - float(np.sum(self.A))
        return float(np.sum(self.B)) / den if den != 0 else math.inf

    def polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """MATLAB idpoly's (A, B) in powers of q^-1: A(q) y = B(q) v with
        A = [1, -A_0, ..., -A_{n-1}] and B = [0 x nk, B_0, ..., B_{m-1}] (nk = delay + 1)."""
        a = np.concatenate(([1.0], -self.A))
        b = np.concatenate((np.zeros(int(self.delay) + 1), self.B))
        return a, b

    def to_control(self) -> Any:
        """The model as a python-control discrete transfer function from v [u_unit] to
        y [y_unit] with ``dt`` [s] (needs the optional extra ``softtwin[control]``)."""
        import importlib

        try:  # optional, looked up at call time: controllers/ itself needs numpy only
            control = importlib.import_module("control")
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ArxModelError(
                "to_control needs python-control; install softtwin[control]"
            ) from exc
        a, b = self.polynomials()
        size = max(a.size, b.size)  # multiply both by z^(size-1): descending powers of z
        num = np.concatenate((b, np.zeros(size - b.size)))
        den = np.concatenate((a, np.zeros(size - a.size)))
        return control.tf(np.trim_zeros(num, "f"), den, self.dt)

    # ---- file format -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        n, m, nk = self.matlab_orders
        poles = self.poles()
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "dt_s": self.dt,
            "orders": {
                "paper": {"n": n, "m": m, "delay": int(self.delay)},
                "matlab": {"na": n, "nb": m, "nk": nk},
            },
            "equation": "y(k+1) = sum_i A[i] y(k-i) + sum_j B[j] v(k-delay-j) + d(k);"
            " y = theta - y_offset, v = u - u_offset",
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "A_std": None if self.A_std is None else self.A_std.tolist(),
            "B_std": None if self.B_std is None else self.B_std.tolist(),
            "output": {"name": "bending angle", "unit": self.y_unit, "offset": self.y_offset},
            "input": {"name": "chamber pressure", "unit": self.u_unit, "offset": self.u_offset},
            "noise_std": self.noise_std,
            "residual_bound": self.residual_bound,
            "poles": [[float(p.real), float(p.imag)] for p in poles],
            "stable": self.is_stable(),
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ArxModel:
        if d.get("format") != FORMAT_NAME:
            raise ArxModelError(f"format = {d.get('format')!r}; expected {FORMAT_NAME!r}")
        if d.get("version") != FORMAT_VERSION:
            raise ArxModelError(f"version = {d.get('version')!r}; supported: {FORMAT_VERSION}")
        try:
            return cls(
                A=np.asarray(d["A"], dtype=float),
                B=np.asarray(d["B"], dtype=float),
                dt=float(d["dt_s"]),
                delay=int(d["orders"]["paper"]["delay"]),
                y_offset=float(d["output"]["offset"]),
                u_offset=float(d["input"]["offset"]),
                y_unit=str(d["output"]["unit"]),
                u_unit=str(d["input"]["unit"]),
                A_std=None if d.get("A_std") is None else np.asarray(d["A_std"], dtype=float),
                B_std=None if d.get("B_std") is None else np.asarray(d["B_std"], dtype=float),
                noise_std=d.get("noise_std"),
                residual_bound=d.get("residual_bound"),
                meta=dict(d.get("meta") or {}),
            )
        except KeyError as exc:
            raise ArxModelError(f"model file lacks the key {exc.args[0]!r}") from None

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> ArxModel:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except FileNotFoundError:
            raise ArxModelError(f"model file {str(path)!r} does not exist") from None
        except json.JSONDecodeError as exc:
            raise ArxModelError(f"model file {str(path)!r} is not JSON: {exc}") from None
        return cls.from_dict(d)
