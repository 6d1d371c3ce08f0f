"""An identified model for other tools: MATLAB's idpoly convention in a ``.mat`` file.

MATLAB reads it with ``s = load('model.mat'); m = idpoly(s.A, s.B, 1, 1, 1, s.NoiseVariance,
s.Ts)``; the fields are A(q) = 1 + a1 q^-1 + ... + ana q^-na, B(q) with nk leading zeros, the
orders ``na nb nk``, the sample time ``Ts`` [s], the operating point and the units.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.arx_model import ArxModel


def export_mat(model: ArxModel, path: str | Path) -> Path:
    """Write ``model`` to ``path`` (MATLAB 5 .mat, row vectors); returns the path."""
    from scipy.io import savemat

    a, b = model.polynomials()
    na, nb, nk = model.matlab_orders
    path = Path(path)
    savemat(
        path,
        {
            "A": a.reshape(1, -1),
            "B": b.reshape(1, -1),
            "na": float(na),
            "nb": float(nb),
            "nk": float(nk),
            "Ts": float(model.dt),
            "NoiseVariance": float(model.noise_std**2) if model.noise_std else 0.0,
            "y_offset": float(model.y_offset),
            "u_offset": float(model.u_offset),
            "OutputUnit": model.y_unit,
            "InputUnit": model.u_unit,
            "poles": np.asarray(model.poles()).reshape(1, -1),
        },
        oned_as="row",
    )
    return path
