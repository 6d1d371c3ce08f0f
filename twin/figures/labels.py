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

# (linestyle, marker) pairs: lines stay apart in greyscale and where colours overlap
STYLES: tuple[tuple[Any, str], ...] = (
    ("-", ""),
    ("--", "o"),
    ("-.", "s"),
    ((0, (6, 2, 2, 2)), "^"),
    ((0, (5, 1, 1, 1, 1, 1)), "D"),
    ((0, (1, 1)), "v"),
    ((0, (8, 2)), "x"),
)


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
