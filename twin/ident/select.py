"""Order selection: fit a grid of structures, score them on held-out data, pick a parsimonious one.

Rule (in the spirit of MATLAB ``arxstruc``/``selstruc``, but scored by free-run simulation, which is
how the controllers use the model): among stable candidates (all, if none is stable), take the best
free-run fit % on the validation data; then choose the candidate with the fewest parameters whose
validation fit is within ``tol_pct`` percentage points of that best (ties: higher fit). Without
validation data the estimation free-run fit is used and the choice is flagged.

Candidates the controllers can use come first: stable, minimum-phase (the SMC's equivalent
control inverts B(z)) and with B_0 positive and significant. The fit given up for that is stated
in the rule and warned about beyond ``MAX_USABLE_LOSS_PCT`` points; only when no candidate
qualifies is a stable one of any kind chosen, with a warning that the SMC will refuse it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from twin.ident._threads import single_blas_thread
from twin.ident.data import IdentData, IdentificationError, Offset, operating_point
from twin.ident.fit import FitResult, fit_arx
from twin.ident.regressors import check_orders, first_target
from twin.ident.validate import evaluate

# fit % a usable (minimum-phase) model may lose against the best stable one before a warning
MAX_USABLE_LOSS_PCT = 5.0

DEFAULT_TOL_PCT = 0.5


@dataclass
class Selection:
    """Every candidate's evaluation row, its fit, and the chosen index."""

    candidates: list[dict[str, Any]]
    fits: list[FitResult | None]
    index: int
    rule: str
    score_key: str
    warnings: list[str] = field(default_factory=list)

    @property
    def best(self) -> FitResult:
        fit = self.fits[self.index]
        assert fit is not None
        return fit

    @property
    def best_row(self) -> dict[str, Any]:
        return self.candidates[self.index]


def parse_range(text: str) -> list[int]:
    """'1-6' -> [1..6], '3' -> [3], '1,3,5' -> [1, 3, 5]."""
    out: list[int] = []
    try:
        for part in str(text).split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise IdentificationError(
            f"order range {text!r}; allowed: N, LO-HI or a comma list such as 1,3,5"
        ) from None
    return sorted(set(out))


@single_blas_thread()
def grid_search(
    est: IdentData,
    val: IdentData | None,
    n_values: Sequence[int],
    m_values: Sequence[int],
    delay: int = 0,
    method: str = "ls",
    offset: Offset = "initial",
    tol_pct: float = DEFAULT_TOL_PCT,
    for_control: bool = True,
) -> Selection:
    """Fit every (n, m) of the grid at ``delay`` on the same estimation rows and select one.

    ``for_control``: prefer models the SMC can use (stable, minimum-phase, B_0 significant);
    False selects by fit among the stable ones only (e.g. to recover a system's true order)."""
    structures = [(int(n), int(m)) for n in n_values for m in m_values]
    if not structures:
        raise IdentificationError("the order grid is empty")
    for n, m in structures:
        check_orders(n, m, delay)
    start = max(first_target(n, m, delay) for n, m in structures)
    need = start + max(n + m for n, m in structures) + 1
    if len(est) < need:
        n_hi, m_hi = max(structures, key=lambda s: s[0] + s[1])
        raise IdentificationError(
            f"{len(est)} estimation samples are too few for the order grid up to (n={n_hi},"
            f" m={m_hi}, delay={delay}); need at least {need}"
        )
    # One operating point for the whole grid, so the candidates differ only in structure.
    op = operating_point(est, offset)
    rows: list[dict[str, Any]] = []
    fits: list[FitResult | None] = []
    for n, m in structures:
        try:
            fit = fit_arx(est, n, m, delay, method, op, start)
        except IdentificationError as exc:
            rows.append({"n": n, "m": m, "delay": delay, "method": method, "error": str(exc)})
            fits.append(None)
            continue
        rows.append(evaluate(fit, est, val))
        fits.append(fit)
    return _choose(rows, fits, tol_pct, val is not None, for_control)


def _choose(
    rows: list[dict[str, Any]],
    fits: list[FitResult | None],
    tol_pct: float,
    has_val: bool,
    for_control: bool = True,
) -> Selection:
    warnings: list[str] = []
    key = "fit_free_run_val_pct" if has_val else "fit_free_run_est_pct"
    ok = [i for i, r in enumerate(rows) if "error" not in r and r.get(key) is not None]
    if has_val and not ok:
        warnings.append("validation data too short to score; scored on estimation data")
        key = "fit_free_run_est_pct"
        ok = [i for i, r in enumerate(rows) if "error" not in r]
    elif not has_val:
        warnings.append("no validation data: scored on estimation data")
    if not ok:
        raise IdentificationError(f"no order could be fitted: {rows[0].get('error', '?')}")
    for i in ok:
        rows[i]["max_zero_abs"] = _max_zero_abs(rows[i].get("B", [1.0]))
        rows[i]["minimum_phase"] = rows[i]["max_zero_abs"] < 1.0
    stable = [i for i in ok if rows[i]["stable"]]
    # usable by the controller: the SMC inverts B(z) (a zero outside the unit circle diverges)
    # and divides by B_0
    pool = [i for i in stable if _usable(rows[i])]
    usable = "stable, minimum-phase, B0 > 0 and significant"
    if not stable:
        warnings.append("no candidate is stable; choosing among unstable models")
        pool, usable = ok, "any"
    elif not for_control:
        pool, usable = stable, "stable"
    elif not pool:
        pool, usable = stable, "stable"
        warnings.append(
            "no stable minimum-phase candidate with a positive, significant B0: the SMC refuses the"
            " selected model (identify with a smaller --nb, or more/other excitation)"
        )
    best = max(rows[i][key] for i in pool)
    near = [i for i in pool if rows[i][key] >= best - tol_pct]
    index = min(near, key=lambda i: (rows[i]["n_params"], -rows[i][key]))
    for i, r in enumerate(rows):
        r["selected"] = i == index
    overall = max(rows[i][key] for i in (stable or ok))
    rule = f"{usable} first; best {key} = {best:.3f} %; fewest parameters within {tol_pct:g} points"
    if overall > best:
        rule += f" (the best stable candidate of any kind: {overall:.3f} %)"
        if overall - best > MAX_USABLE_LOSS_PCT:
            warnings.append(
                f"the best usable model fits {overall - best:.1f} points worse than the best"
                f" stable one ({best:.1f} % vs {overall:.1f} %; allowed loss"
                f" {MAX_USABLE_LOSS_PCT:g} points): check the excitation"
            )
    return Selection(rows, fits, index, rule, key, warnings)


def _usable(row: dict[str, Any]) -> bool:
    """What the SMC takes: zeros inside the unit circle, B_0 > 0 (more pressure bends further:
    the chamber maps a positive command to a positive angle) and significantly non-zero."""
    return bool(row["minimum_phase"] and row.get("B0", 1.0) > 0 and row.get("B0_significant", True))


def _max_zero_abs(b: Sequence[float]) -> float:
    """Largest |z| of the zeros of B(z) = B_0 z^(m-1) + ... + B_(m-1) (0 when m = 1)."""
    import numpy as np

    coeffs = np.trim_zeros(np.asarray(b, dtype=float), "b")
    if coeffs.size < 2:
        return 0.0
    return float(np.max(np.abs(np.roots(coeffs))))
