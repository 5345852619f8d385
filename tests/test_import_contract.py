"""The package's dependency rule, checked on the source (invariants tier).

Stages, lowest first; a module may import only from its own stage or from lower ones, at module
level or inside a function alike (a lazy import is still a dependency):

    core  <-  excitation  <-  model  <-  transient  <-  solve  <-  io  <-  fmi  <-  cli, reports

The drawing modules of ``gearbox.plot`` that draw results through their public attributes import
nothing of gearbox but core and each other (``results``, ``campbell``, ...: "leaf" drawing), so
the result types' ``.plot()`` methods may use them from any stage; the drawing of run logs
(``plot.logs``) sits with fmi, above io. ``gearbox.study`` sits with cli and reports. Also: no import circles
between modules, no module ``__getattr__``, no import of another module's private names, and
importing gearbox pulls in neither scipy, matplotlib nor pythonfmu.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "gearbox"
FLOORS = {"core": 0, "excitation": 1, "model": 2, "transient": 3, "solve": 4, "io": 5,
          "fmi": 6, "plot": 6, "cli": 7, "reports": 7, "study": 7}
PLOT_LEAVES = ("gearbox.plot.results", "gearbox.plot.campbell")


def module_name(path: Path) -> str:
    parts = ("gearbox",) + path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE.rglob("*.py")
            if "sources" not in p.relative_to(PACKAGE).parts}


def imports(path: Path, name: str):
    """(target module, imported names, line) of every gearbox import in a module."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    known = modules()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("gearbox"):
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                yield (sub if sub in known else target), alias.name, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("gearbox"):
                    yield alias.name, None, node.lineno


def floor(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2 or module in PLOT_LEAVES:
        return None
    return FLOORS.get(parts[1])


def test_every_stage_has_a_floor():
    stages = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert stages - {"data"} <= set(FLOORS), stages - set(FLOORS)


def test_stages_import_only_their_own_floor_or_lower():
    wrong = []
    for name, path in modules().items():
        mine = floor(name)
        for target, _, line in imports(path, name):
            if target == "gearbox" or target.startswith("gearbox.core"):
                if target == "gearbox" and name != "gearbox":
                    wrong.append(f"{name}:{line} imports the top-level package (a circle)")
                continue
            if name in PLOT_LEAVES:
                if target not in PLOT_LEAVES:
                    wrong.append(f"{name}:{line} imports {target} (a drawing leaf imports only "
                                 "core and the other leaves)")
                continue
            theirs = floor(target)
            if target in PLOT_LEAVES or mine is None or theirs is None:
                continue
            if theirs > mine:
                wrong.append(f"{name}:{line} imports {target} (floor {theirs} above {mine})")
    assert not wrong, "\n".join(wrong)


def test_no_import_circles_between_modules():
    graph = {name: {t for t, _, _ in imports(path, name) if t != name and t != "gearbox"}
             for name, path in modules().items()}
    # a package's __init__ is not an edge of its modules (they do not execute it by name)
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, "\n".join(cycles)


def test_no_module_getattr_and_no_private_imports():
    wrong = []
    for name, path in modules().items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        if any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in tree.body):
            wrong.append(f"{name}: module __getattr__")
        for target, imported, line in imports(path, name):
            if imported and imported.startswith("_") and not imported.startswith("__"):
                wrong.append(f"{name}:{line} imports private {target}.{imported}")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("module", ["gearbox", "gearbox.transient.methods"])
def test_importing_gearbox_needs_no_scipy_matplotlib_or_pythonfmu(module):
    code = (f"import sys, {module}; heavy = [m for m in ('scipy', 'matplotlib', 'pythonfmu') "
            "if m in sys.modules]; print(heavy); sys.exit(1 if heavy else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
