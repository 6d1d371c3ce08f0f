"""Names and line styles a reader of the paper recognises, for the run labels of the jobs.

``smc_b25`` -> "SMC b=25", ``pid_k1_1_k2_1.5`` -> "PID k1=1, k2=1.5", ``pid_zn`` ->
"PID (Ziegler-Nichols)", ``open`` -> "open loop", ``open_p30kPa`` -> "open loop, 30 kPa".
Unknown labels are shown as they are.
"""

from __future__ import annotations

import re
from typing import Any

_PATTERNS: tuple[tuple[str, str], ...] = (
    (r"open", "open loop"),
    (r"open_p(?P<p>[-0-9.e]+)kPa", "open loop, {p} kPa"),
    (r"pid_zn", "PID (Ziegler-Nichols)"),
    (r"pid_k1_(?P<k1>[-0-9.e]+)_k2_(?P<k2>[-0-9.e]+)", "PID k1={k1}, k2={k2}"),
    (r"smc_(?P<name>m|b|k)(?P<v>[-0-9.e]+)", "SMC {name}={v}"),
)

# (linestyle, marker) pairs: lines stay apart in greyscale and where colours overlap; never
# dotted (":" is the SMC's impedance target)
STYLES: tuple[tuple[Any, str], ...] = (
    ("-", ""),
    ("--", "o"),
    ("-.", "s"),
    ((0, (6, 2, 2, 2)), "^"),
    ((0, (5, 1, 1, 1, 1, 1)), "D"),
    ((0, (8, 2)), "x"),
)
# one look per controller family: colours and dashes by family, members by marker and width
# (two runs whose traces coincide, the paper's two PIDs, stay visible: a wide line under a
# narrow one, markers at different phases)
_FAMILIES: dict[str, dict[str, Any]] = {
    "open": {"colors": ("k",), "ls": "-", "markers": ("",)},
    "smc": {"colors": ("C0", "C2", "C9", "C5"), "ls": "-", "markers": ("", "o", "s", "^")},
    "pid": {"colors": ("C1", "C3", "C6"), "ls": (0, (6, 2)), "markers": ("s", "o", "D")},
    "pid_zn": {"colors": ("C4",), "ls": "-.", "markers": ("^",)},
}


def display_label(label: str) -> str:
    """The paper's name for the run ``label``."""
    for pattern, text in _PATTERNS:
        m = re.fullmatch(pattern, label)
        if m:
            return text.format(**m.groupdict())
    return label


def line_style(i: int) -> dict[str, Any]:
    """Matplotlib keyword arguments of the ``i``-th line: colour, dash pattern and marker."""
    ls, marker = STYLES[i % len(STYLES)]
    return {"color": f"C{i % 10}", "ls": ls, "marker": marker or None, "markevery": 0.08}


def family(label: str) -> str | None:
    """The controller family of a run label: open, smc, pid (by hand), pid_zn; None if unknown."""
    if label == "pid_zn" or label.startswith("pid_zn"):
        return "pid_zn"
    for name in ("open", "smc", "pid"):
        if label == name or label.startswith(name + "_"):
            return name
    return None


def run_styles(labels: list[str]) -> dict[str, dict[str, Any]]:
    """Matplotlib keyword arguments per run: the family's colour and dashes, the member's marker,
    width and marker phase (so two runs of one family stay apart even where they coincide)."""
    out: dict[str, dict[str, Any]] = {}
    seen: dict[str, int] = {}
    for i, label in enumerate(labels):
        fam = family(label)
        if fam is None:
            out[label] = {**line_style(i), "lw": 1.4}
            continue
        k = seen.get(fam, 0)
        seen[fam] = k + 1
        f = _FAMILIES[fam]
        marker = f["markers"][k % len(f["markers"])]
        out[label] = {
            "color": f["colors"][k % len(f["colors"])],
            "ls": f["ls"],
            "marker": marker or None,
            "markevery": (0.02 + 0.03 * k, 0.09),
            "lw": max(0.9, 2.6 - 1.2 * k),
            "zorder": 2 + k,
        }
    return out
