"""Deactuation metrics, defined once (the CLI's JSON uses these names).

Angles are measured from the reference: e = theta - theta_ref, and the release angle sets the sign
(the side the robot starts on is "positive"). All inputs SI (s, rad); outputs in the units their
names say (deg, s, deg s).

- ``release_angle_deg``: the angle at release;
- ``swing_deg``: max angle minus min angle after release (the paper's "vibration amplitude");
- ``overshoot_deg``: how far the angle goes past the reference on the far side (0 if never);
- ``residual_vibration_deg``: peak-to-peak angle after the first crossing of the reference
  (0 if it never crosses);
- ``settled``: whether |e| is inside 2% of |release angle| at the end of the record;
- ``settling_time_s``: the last time after release that |e| exceeds 2% of |release angle|
  (0 if it never does; ``None`` if the run never settles: still outside at the end);
- ``settling_time_1deg_s``: the same for a fixed +-1 deg band (``None`` if never inside);
- ``iae_deg_s``: integral of |e| after release (trapezoidal);
- ``share_below_zero``: share of samples after release on the far side of the reference;
- ``histogram_counts``: counts of e in [-10, 10] deg with 1 deg bins (the paper's figure 8).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

RAD2DEG = 180.0 / math.pi
METRIC_NAMES = (
    "release_angle_deg",
    "swing_deg",
    "overshoot_deg",
    "residual_vibration_deg",
    "settling_time_s",
    "settling_time_1deg_s",
    "iae_deg_s",
    "share_below_zero",
)
HISTOGRAM_EDGES_DEG = np.arange(-10.0, 10.0 + 0.5, 1.0)


def _last_exceed_time(t: np.ndarray, e: np.ndarray, band: float) -> float | None:
    outside = np.flatnonzero(np.abs(e) > band)
    if outside.size == 0:
        return 0.0
    if outside[-1] == e.size - 1:
        return None  # still outside at the end: it never settled within the record
    return float(t[outside[-1]] - t[0])


def deactuation_metrics(
    t_s: np.ndarray,
    angle_rad: np.ndarray,
    release_index: int = 0,
    reference_rad: np.ndarray | float = 0.0,
) -> dict[str, Any]:
    """Metrics of the response from ``release_index`` on (see the module docstring)."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(angle_rad, dtype=float)
    ref = np.broadcast_to(np.asarray(reference_rad, dtype=float), y.shape)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"t_s and angle_rad must be 1-D of one length; got {t.shape}, {y.shape}")
    if not 0 <= release_index < t.size - 1:
        raise ValueError(f"release_index = {release_index}; allowed: 0..{t.size - 2}")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(t))):
        raise ValueError("angle_rad and t_s must be finite")
    t, e = t[release_index:], (y - ref)[release_index:]
    e0 = float(e[0])
    sign = 1.0 if e0 >= 0 else -1.0
    es = sign * e * RAD2DEG  # positive on the release side
    crossed = np.flatnonzero(es < 0)
    overshoot = float(max(0.0, -es.min()))
    residual = 0.0
    if crossed.size:
        after = es[crossed[0] :]
        residual = float(after.max() - after.min())
    counts, _ = np.histogram(es, bins=HISTOGRAM_EDGES_DEG)
    settling = _last_exceed_time(t, es, 0.02 * abs(e0) * RAD2DEG)
    return {
        "release_angle_deg": float(e0 * RAD2DEG),
        "swing_deg": float(es.max() - es.min()),
        "overshoot_deg": overshoot,
        "residual_vibration_deg": residual,
        "settled": settling is not None,
        "settling_time_s": settling,
        "settling_time_1deg_s": _last_exceed_time(t, es, 1.0),
        "iae_deg_s": float(np.trapezoid(np.abs(es), t)),
        "share_below_zero": float(np.mean(es < 0)),
        "histogram_counts": [int(c) for c in counts],
    }


def _cell(value: object) -> str:
    return "never" if value is None else f"{float(value):.3f}"  # type: ignore[arg-type]


def format_metrics_table(rows: dict[str, dict[str, Any]]) -> str:
    """A plain-text table: one row per run, one column per metric."""
    heads = ["run", *METRIC_NAMES]
    table = [heads]
    for name, mt in rows.items():
        table.append([name] + [_cell(mt[k]) for k in METRIC_NAMES])
    widths = [max(len(r[i]) for r in table) for i in range(len(heads))]
    lines = [
        "  ".join(
            c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        )
        for r in table
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
