"""The layers of softtwin, read from the source with ``ast`` (imports inside functions count too).

The rules are those of ``docs/architecture.md``: which package may import which, no import cycle
between modules, no source file over 450 lines, arguments parsed only in ``twin.cli``, matplotlib
only in ``twin.figures``. Each rule is checked against every module found on disk, so a new
module is covered the day it is added.
"""

from __future__ import annotations

import ast
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_LINES = 450
# Files over the cap, with the reason; each one is a debt, not a precedent.
OVER_CAP: dict[str, str] = {}

# Layer of a module -> the first-party layers it may import (besides itself).
ALLOWED: dict[str, set[str]] = {
    "twin": set(),  # the package root: the version only
    "twin.plant": set(),
    "controllers": set(),
    "twin.physics": {"twin.plant"},
    "twin.ident": {"twin.plant", "controllers", "twin.experiments.runlog"},
    # the rig in three rooms over a shared floor (RigError, realtime)
    "twin.rig": {"twin.plant"},
    # controllers: the on-board image is packed from a controller object (twin.rig.protocol.image)
    "twin.rig.protocol": {"twin.rig", "controllers"},
    "twin.rig.host": {"twin.rig", "twin.rig.protocol", "twin.plant", "twin.experiments.runlog"},
    "twin.rig.board": {"twin.rig", "twin.rig.protocol", "twin.plant", "twin.physics"},
    "twin.rig.bench": {"twin.rig", "twin.rig.host", "twin.plant"},
    "twin.experiments": {"twin.plant", "twin.physics", "twin.ident", "controllers"},
    "twin.calibration": {"twin.plant", "twin.physics", "twin.ident", "twin.experiments"},
    "twin.figures": {"twin.plant", "twin.physics", "twin.experiments", "twin.calibration"},
    "twin.viz": {
        "twin.plant",
        "twin.physics",
        "twin.experiments",
        "twin.calibration",
        "controllers",
    },
    "twin.cli": {
        "twin",
        "twin.plant",
        "twin.physics",
        "twin.ident",
        "twin.rig",
        "twin.rig.protocol",
        "twin.rig.host",
        "twin.rig.board",
        "twin.experiments",
        "twin.calibration",
        "twin.figures",
        "twin.viz",
        "controllers",
    },
}
LAYERS = sorted(ALLOWED, key=len, reverse=True)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    files = sorted((ROOT / "twin").rglob("*.py")) + sorted((ROOT / "controllers").rglob("*.py"))
    return {_module_name(p): p for p in files}


def layer(module: str) -> str:
    return next(x for x in LAYERS if module == x or module.startswith(x + "."))


def _resolve(name: str) -> str | None:
    """The first-party module an import names (``from a.b import c``: ``a.b.c`` if a module)."""
    known = modules()
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def _type_checking_only(tree: ast.Module) -> set[int]:
    """ids of the import nodes inside ``if TYPE_CHECKING:`` blocks: annotations only, never run."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            skip |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return skip


@cache
def imports(module: str) -> frozenset[str]:
    """First-party modules ``module`` imports anywhere in its body (functions included; the
    annotation-only imports under ``if TYPE_CHECKING:`` excepted, as they never run)."""
    tree = ast.parse(modules()[module].read_text(encoding="utf-8"))
    skip = _type_checking_only(tree)
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            target = _resolve(n)
            if target and target != module:
                out.add(target)
    return frozenset(out)


@cache
def third_party(module: str) -> frozenset[str]:
    tree = ast.parse(modules()[module].read_text(encoding="utf-8"))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return frozenset(out - {"twin", "controllers"})


def _is_bench(module: str) -> bool:
    return module.rsplit(".", 1)[-1] == "bench"


def test_the_rules_see_every_package():
    # a rule set that matched nothing would pass whatever the code does
    found = {layer(m) for m in modules()}
    assert found == set(ALLOWED)
    assert len(modules()) > 60
    assert "twin.experiments.episode" in imports("twin.experiments.deactuation")
    # imports inside functions are seen: cli.commands imports the rig only inside open_plant
    assert "twin.cli.rig" in imports("twin.cli.commands")


@pytest.mark.parametrize("module", sorted(modules()))
def test_imports_follow_the_layers(module):
    mine = layer(module)
    bad = sorted(t for t in imports(module) if layer(t) != mine and layer(t) not in ALLOWED[mine]
                 and t not in ALLOWED[mine])  # fmt: skip
    assert bad == [], f"{module} ({mine}) may not import {bad}; allowed: {sorted(ALLOWED[mine])}"


def test_nothing_outside_the_cli_imports_it():
    offenders = sorted(
        (m, t)
        for m in modules()
        if layer(m) != "twin.cli"
        for t in imports(m)
        if layer(t) == "twin.cli"
    )
    assert offenders == []


def test_no_library_module_imports_a_bench_module():
    offenders = sorted((m, t) for m in modules() for t in imports(m) if _is_bench(t))
    assert offenders == []


def test_no_import_cycle_between_modules():
    # explicit imports only: the implicit import of a package's __init__ before its submodule
    # is Python's, and an __init__ re-exporting its submodules would otherwise be a cycle
    graph = {m: imports(m) for m in modules()}
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    cycles: list[list[str]] = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append([*stack[stack.index(t) :], t])
            elif t not in state:
                visit(t, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert cycles == []


def test_controllers_import_numpy_only():
    allowed = {"numpy", "__future__", *sys.stdlib_module_names}
    bad = {m: sorted(third_party(m) - allowed) for m in modules() if layer(m) == "controllers"}
    assert {m: b for m, b in bad.items() if b} == {}


def test_only_the_cli_parses_arguments_and_only_figures_use_matplotlib():
    argparse_users = sorted(
        m
        for m in modules()
        if "argparse" in third_party(m) and layer(m) != "twin.cli" and not _is_bench(m)
    )
    mpl_users = sorted(
        m for m in modules() if "matplotlib" in third_party(m) and layer(m) != "twin.figures"
    )
    assert (argparse_users, mpl_users) == ([], [])


@pytest.mark.parametrize("layer_name", ["twin.physics", "twin.experiments", "twin.figures"])
def test_lower_layers_do_not_print(layer_name):
    printing = sorted(
        m
        for m in modules()
        if layer(m) == layer_name
        for node in ast.walk(ast.parse(modules()[m].read_text(encoding="utf-8")))
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print"
    )
    assert printing == []


def test_every_package_says_what_it_is_and_what_it_may_import():
    for pkg in ALLOWED:
        path = modules().get(pkg)
        if path is None or path.name != "__init__.py" or pkg == "twin":
            continue
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        assert "May import" in doc, f"{pkg}/__init__.py docstring lacks 'May import'"


def test_no_source_file_over_the_line_cap():
    files = [*modules().values(), *(ROOT / "scripts").glob("*.py"), *(ROOT / "tests").glob("*.py")]
    over = {
        str(p.relative_to(ROOT)): n
        for p in files
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert set(over) == set(OVER_CAP), f"over {MAX_LINES} lines: {over}"


def test_capabilities_are_declared_and_match_what_the_code_does():
    import inspect

    from controllers.open_loop import OpenLoop
    from controllers.pid import PidController
    from controllers.smc import SmcController
    from twin.physics.twin_plant import TwinPlant
    from twin.plant import Plant
    from twin.rig.host.plant import RigPlant

    for cls in (TwinPlant, RigPlant):
        for cap in ("regulates_pressure", "has_pressure_sensors", "reports_body_poses"):
            assert cap in vars(cls), f"{cls.__name__} does not declare {cap}"
        assert hasattr(cls, "body_poses") == (vars(cls)["reports_body_poses"] is True)
    assert isinstance(TwinPlant(), Plant)
    for cls in (OpenLoop, PidController, SmcController):
        takes = "u_applied_prev" in inspect.signature(cls.step).parameters
        assert vars(cls)["takes_applied_input"] is takes, cls.__name__


# The objects whose capabilities are declared (twin.plant.Plant, OnBoardPlant, a controller's
# takes_applied_input, ...) by the names the code gives them; a getattr/hasattr with a fixed
# attribute name on one of them guesses what the type should say.
DECLARED_NAMES = frozenset(
    {"plant", "_plant", "ctrl", "controller", "inner", "board", "driver", "_link", "record",
     "run", "log"}
)  # fmt: skip


def capability_sniffs(source: str) -> list[str]:
    """``getattr(x, "name", ...)`` / ``hasattr(x, "name")`` on a plant, controller, driver, log
    or record (by its name, or ``self`` inside a ``...Plant`` / ``...Controller`` class), as
    ``line: call`` texts. A computed attribute name (a loop over dataclass fields, a wrapper's
    ``__getattr__`` forwarding) is not a guess and is not reported."""
    tree = ast.parse(source)
    owner: dict[int, str] = {}
    for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
        for n in ast.walk(cls):
            owner[id(n)] = cls.name
    found = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("getattr", "hasattr") and len(node.args) >= 2):  # fmt: skip
            continue
        if not (isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str)):
            continue
        target = node.args[0]
        name = target.id if isinstance(target, ast.Name) else getattr(target, "attr", None)
        in_class = owner.get(id(node), "")
        if name in DECLARED_NAMES or (
            name == "self" and in_class.endswith(("Plant", "Controller"))
        ):
            found.append(f"{node.lineno}: {ast.unparse(node)}")
    return found


def test_the_sniffing_rule_sees_a_sniff():
    # the rule itself must be able to fail
    src = (
        "def f(plant, ctrl, cfg, name):\n"
        "    a = getattr(plant, 'log', None)\n"
        "    b = hasattr(ctrl, 'close')\n"
        "    c = getattr(self.driver, '_link', None)\n"
        "    d = getattr(cfg, name)\n"  # computed: not a guess
        "class TwinPlant:\n"
        "    def g(self):\n"
        "        return getattr(self, '_warn0', None)\n"
    )
    assert [s.split(":")[0] for s in capability_sniffs(src)] == ["2", "3", "4", "8"]


@pytest.mark.parametrize("module", sorted(modules()))
def test_capabilities_are_declared_not_sniffed(module):
    found = capability_sniffs(modules()[module].read_text(encoding="utf-8"))
    assert found == [], f"{module}: declare it on the type instead: {found}"
