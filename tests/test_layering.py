"""The package layout is the architecture: imports run downwards only, and no module imports itself round.

Every ``import`` and ``from … import`` in ``pipeline/`` (installed as the package ``ftcollide``) is read
with `ast`, lazy ones inside functions included, and resolved to the module it names. The command line
(``cli/``, installed as ``ftcollide.cli``) sits above every layer: the library never imports it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "pipeline"
PACKAGE = "ftcollide"  # what pipeline/ installs as (pyproject.toml, [tool.setuptools.package-dir])

# Each layer may import itself and the layers below it; `report` and `sim` stand side by side, and `live` (the
# guard on the cell's wires) beside the facade, over the drivers.
ALLOWED = {
    "base": set(),
    "robot": {"base"},
    "io": {"base", "robot"},
    "stages": {"base", "robot", "io"},
    "report": {"base", "robot", "io", "stages"},
    "sim": {"base", "robot", "io", "stages"},
    "top": {"base", "robot", "io", "stages", "report", "sim"},
    "live": {"base", "robot", "io", "stages", "report", "top"},  # a watch writes a run's report folder
    "facade": {"base", "robot", "io", "stages", "report", "sim", "top"},
    "cli": {"base", "robot", "io", "stages", "report", "sim", "top", "live", "facade"},
}
TOP = ("run", "batch", "api", "options")  # the drivers: the package's only modules beside its __init__
MAX_TOP_MODULES = 8


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = (PACKAGE, *path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def layer_of(module: str) -> str:
    parts = module.split(".")
    if len(parts) == 1:
        return "facade"  # the package itself: its __init__ names the public API, which lives in every layer
    if parts[1] in ALLOWED and parts[1] not in ("top", "facade"):  # a subpackage, or the command line
        return parts[1]
    if parts[1] in TOP:
        return "top"
    raise AssertionError(f"{module}: a module outside every layer; give it a package or a place in the table")


def imports_of(path: Path, modules: set[str], root: Path = ROOT) -> list[tuple[int, str]]:
    """``(line, module)`` for every import in ``path`` of a module of the package, lazy ones included."""
    me = module_name(path, root)
    package = me.split(".") if path.name == "__init__.py" else me.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == PACKAGE]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package[: len(package) - node.level + 1]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            if base.split(".")[0] != PACKAGE:
                continue
            for alias in node.names:  # `from .robot import kernels` names a module, `from .x import f` a name
                sub = f"{base}.{alias.name}"
                found.append((node.lineno, sub if sub in modules else base))
    return [(line, m) for line, m in found if m != me]


def graph(root: Path = ROOT) -> dict[str, list[tuple[int, str]]]:
    files = sorted(root.rglob("*.py"))
    modules = {module_name(f, root) for f in files}
    return {module_name(f, root): imports_of(f, modules, root) for f in files}


def upward_imports(g: dict[str, list[tuple[int, str]]]) -> list[str]:
    bad = []
    for mod, deps in g.items():
        mine = layer_of(mod)
        for line, dep in deps:
            theirs = layer_of(dep)
            if theirs != mine and theirs not in ALLOWED[mine]:
                bad.append(f"{mod}:{line} imports {dep} ({mine} may not import {theirs})")
    return bad


def cycles(g: dict[str, list[tuple[int, str]]], root: Path = ROOT) -> list[list[str]]:
    """Strongly connected groups of more than one module (Tarjan), with package __init__s as no edges."""
    edges = {m: sorted({d for _, d in deps if d in g and d != PACKAGE and d != m
                        and not (root / Path(*d.split(".")[1:]) / "__init__.py").exists()})
             for m, deps in g.items()}
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_no_package_imports_a_package_above_it():
    assert upward_imports(graph()) == []


def test_no_import_cycles_between_modules():
    assert cycles(graph()) == []


def test_the_top_level_holds_the_entry_points_only():
    """Beside its ``__init__`` the package's top level holds the drivers (`TOP`), at most `MAX_TOP_MODULES`
    modules in all: everything else sits in the subpackage of its subsystem."""
    top = sorted(p.stem for p in ROOT.glob("*.py"))
    assert len(top) <= MAX_TOP_MODULES, top
    assert set(top) <= {"__init__", *TOP}, top


def test_no_import_cycles_in_the_command_line():
    cli = ROOT.parent / "cli"
    g = {f"{PACKAGE}.cli.{f.stem}": _cli_imports(f) for f in sorted(cli.glob("*.py")) if f.stem != "__init__"}
    assert cycles(g, cli) == []


def _cli_imports(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` for every import in a module of ``cli/`` of another module of ``cli/``, lazy ones
    included (``from .app import warn`` names ``ftcollide.cli.app``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:
                found.append((node.lineno, f"{PACKAGE}.cli.{node.module}"))
            elif node.level == 1:
                found += [(node.lineno, f"{PACKAGE}.cli.{a.name}") for a in node.names]
            elif (node.module or "").startswith(f"{PACKAGE}.cli."):
                found.append((node.lineno, node.module or ""))
    return found


def test_every_module_belongs_to_a_layer():
    for mod in graph():
        layer_of(mod)


def test_every_package_says_what_it_is_for_and_what_it_may_import():
    for init in ROOT.rglob("__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))) or ""
        assert len(doc) > 40, init
        if init.parent != ROOT:
            assert "May import" in doc, init


@pytest.fixture
def tree_with(tmp_path):
    """A copy of ``pipeline/`` with one line added to one module."""

    def make(module: str, line: str) -> Path:
        root = tmp_path / "pipeline"
        for f in ROOT.rglob("*.py"):
            dst = root / f.relative_to(ROOT)
            dst.parent.mkdir(parents=True, exist_ok=True)
            dst.write_text(f.read_text(encoding="utf-8"), encoding="utf-8")
        target = root / Path(*module.split(".")[1:]).with_suffix(".py")
        target.write_text(target.read_text(encoding="utf-8") + f"\n\ndef _added():\n    {line}\n", encoding="utf-8")
        return root

    return make


def test_a_lazy_upward_import_is_caught(tree_with):
    root = tree_with("ftcollide.robot.model", "from ..stages.locate import LocateOptions")
    bad = upward_imports(graph(root))
    assert bad == [f"ftcollide.robot.model:{_last_line(root / 'robot/model.py')} imports ftcollide.stages.locate "
                   "(robot may not import stages)"]


def test_a_cycle_within_a_package_is_caught(tree_with):
    root = tree_with("ftcollide.stages.locate", "from .stream import EventStream")
    assert any({"ftcollide.stages.locate", "ftcollide.stages.stream"} <= set(c) for c in cycles(graph(root), root))


def _last_line(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def test_the_library_never_imports_the_command_line(tree_with):
    root = tree_with("ftcollide.run", "from ftcollide.cli.app import warn")
    assert any("imports ftcollide.cli.app (top may not import cli)" in b for b in upward_imports(graph(root)))


def test_no_module_imports_another_modules_private_names():
    """A name with a leading underscore is its module's own: none is imported elsewhere (cli/ included)."""
    found = []
    for path in [*ROOT.rglob("*.py"), *(ROOT.parent / "cli").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module != "__future__":
                found += [f"{path.name}:{node.lineno} {a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert found == []
