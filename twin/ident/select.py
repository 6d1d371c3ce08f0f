"""Order selection: fit a grid of structures, score them on held-out data, pick a parsimonious one.

Rule (in the spirit of MATLAB ``arxstruc``/``selstruc``, but scored by free-run simulation, which is
how the controllers use the model): among stable candidates (all, if none is stable), take the best
free-run fit % on the validation data; then choose the candidate with the fewest parameters whose
validation fit is within ``tol_pct`` percentage points of that best (ties: higher fit). Without
validation data the estimation free-run fit is used and the choice is flagged.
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
) -> Selection:
    """Fit every (n, m) of the grid at ``delay`` on the same estimation rows and select one."""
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
    return _choose(rows, fits, tol_pct, val is not None)


def _choose(
    rows: list[dict[str, Any]], fits: list[FitResult | None], tol_pct: float, has_val: bool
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
    pool = [i for i in ok if rows[i]["stable"]]
    if not pool:
        warnings.append("no candidate is stable; choosing among unstable models")
        pool = ok
    best = max(rows[i][key] for i in pool)
    near = [i for i in pool if rows[i][key] >= best - tol_pct]
    index = min(near, key=lambda i: (rows[i]["n_params"], -rows[i][key]))
    for i, r in enumerate(rows):
        r["selected"] = i == index
    rule = f"stable first; best {key} = {best:.3f} %; fewest parameters within {tol_pct:g} points"
    return Selection(rows, fits, index, rule, key, warnings)
