"""The layering of the source tree, read from the import statements (AST): data flows one
way, profiles -> kinematics -> runtime -> drive interface -> bus or simulator.

* the kinematics core imports only the error tree;
* the config layer imports no runtime, record, CLI or inspection;
* the drivers import nothing of the controller but the error tree and the collector;
* the simulators import no controller at all, only the drivers' packages;
* the runtime (the job's cycle) knows no operator: it imports no control, service or CLI;
* the control room (the controller and its state machine) imports no transport: no
  service, no CLI; the service imports no CLI;
* there is no import cycle between modules (imports inside functions count too).

Also the size rule of the tree: no class above about 400 lines, no function above about 80.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {
    "controller": "hobsync.controller",
    "drivers": "hobsync.drivers",
    "simulators": "hobsync.simulators",
}
MAX_CLASS_LINES = 420
MAX_FUNCTION_LINES = 85


def _modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Every hobsync module ``name`` imports (relative imports resolved; ``from P import M``
    counts as importing ``P.M`` when that is a module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            # ``from P import M`` imports the module P.M when there is one, else names of P
            subs = [f"{base}.{a.name}" for a in node.names]
            targets = [t for t in subs if t in MODULES] or [base]
        for t in targets:
            if t.startswith("hobsync.") and t in MODULES:
                out.add(t)
    out.discard(name)
    return out


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _violations(prefix: str, allowed: tuple[str, ...]) -> list[str]:
    bad = []
    for name, deps in GRAPH.items():
        if not name.startswith(prefix):
            continue
        for d in sorted(deps):
            if not d.startswith(allowed):
                bad.append(f"{name} imports {d}")
    return bad


def test_kinematics_imports_only_errors() -> None:
    allowed = ("hobsync.controller.kinematics", "hobsync.controller.errors")
    assert _violations("hobsync.controller.kinematics", allowed) == []


def test_config_imports_no_runtime() -> None:
    allowed = (
        "hobsync.controller.config",
        "hobsync.controller.kinematics",
        "hobsync.controller.errors",
        "hobsync.drivers.registry",
        "hobsync.drivers.base",
    )
    assert _violations("hobsync.controller.config", allowed) == []


def test_drivers_import_no_runtime() -> None:
    allowed = ("hobsync.drivers", "hobsync.controller.errors", "hobsync.controller.config.collector")
    assert _violations("hobsync.drivers", allowed) == []


def test_simulators_import_no_controller() -> None:
    assert _violations("hobsync.simulators", ("hobsync.simulators", "hobsync.drivers")) == []


def _importers_of(prefix: str, target: str) -> list[str]:
    return [
        f"{n} imports {d}"
        for n, deps in GRAPH.items()
        if n.startswith(prefix)
        for d in sorted(deps)
        if d.startswith(target)
    ]


@pytest.mark.parametrize(
    ("room", "forbidden"),
    [
        ("hobsync.controller.runtime", "hobsync.controller.control"),
        ("hobsync.controller.runtime", "hobsync.controller.service"),
        ("hobsync.controller.runtime", "hobsync.controller.cli"),
        ("hobsync.controller.control", "hobsync.controller.service"),
        ("hobsync.controller.control", "hobsync.controller.cli"),
        ("hobsync.controller.service", "hobsync.controller.cli"),
    ],
)
def test_operator_rooms_layer_one_way(room: str, forbidden: str) -> None:
    assert _importers_of(room, forbidden) == []


def test_no_import_cycles() -> None:
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(GRAPH[node]):
            if state.get(dep) == 1:
                cycles.append([*stack[stack.index(dep) :], dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [])
    assert cycles == [], "\n".join(" -> ".join(c) for c in cycles)


def test_the_graph_is_read() -> None:
    """The checks above see real edges (a broken reader would pass them vacuously)."""
    assert "hobsync.controller.errors" in GRAPH["hobsync.controller.kinematics.helicoid"]
    assert "hobsync.controller.runtime.coupling" in GRAPH["hobsync.controller.runtime.runner"]
    assert "hobsync.controller.control.controller" in GRAPH["hobsync.controller.service.app"]
    assert len(MODULES) > 60


def _long_definitions() -> list[str]:
    out = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            assert node.end_lineno is not None
            lines = node.end_lineno - node.lineno + 1
            limit = MAX_CLASS_LINES if isinstance(node, ast.ClassDef) else MAX_FUNCTION_LINES
            if lines > limit:
                out.append(f"{name}.{node.name}: {lines} lines (limit {limit})")
    return out


@pytest.mark.parametrize("folder", sorted(FOLDERS))
def test_no_oversized_classes_or_functions(folder: str) -> None:
    assert [d for d in _long_definitions() if d.startswith(FOLDERS[folder])] == []
