"""No import circle: the import graph of the package, read from the source with ``ast``, has no cycle.

Every import statement counts: at module level, inside functions (a lazy import that closes a circle is
still a circle) and under ``if TYPE_CHECKING``; relative and absolute; ``from . import x`` is an edge to
the submodule x when there is one, else to the package. The modules are those the install maps
(pyproject.toml's package-dir: ``control/`` is ``zoomvs.control``, and so on). Not counted: the implicit
import of a module's parent package (a package that re-exports its submodules would otherwise be a circle
with each of them), and third-party imports.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]

Graph = dict[str, dict[str, int]]  # module -> {imported module: line of the first import statement}


def package_modules(root: Path) -> dict[str, Path]:
    """Every module of the installed packages by dotted name (a package by its ``__init__.py``), from
    pyproject.toml's package-dir."""
    folders = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    modules = {}
    for package, folder in folders.items():
        for path in (root / folder).rglob("*.py"):
            parts = path.relative_to(root / folder).with_suffix("").parts
            name = ".".join((package, *parts[:-1]) if parts[-1] == "__init__" else (package, *parts))
            modules[name] = path
    return modules


def import_graph(modules: dict[str, Path]) -> Graph:
    """The edges of every import statement of each module to the package's modules."""
    graph: Graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [_module_of(alias.name, modules) for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else _module_of(base, modules)
                           for alias in node.names]
            for target in targets:
                if target is not None and target != name:
                    edges[target] = min(edges.get(target, node.lineno), node.lineno)
        graph[name] = edges
    return graph


def _module_of(dotted: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of ``dotted`` that is one of ``modules`` (None: a third-party import)."""
    parts = dotted.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in modules:
            return ".".join(parts[:end])
    return None


def circular_components(graph: Graph) -> list[list[str]]:
    """The strongly connected components of more than one module (each module in one reaches every
    other and is reached back), sorted (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        while work:
            v, successors = work[-1]
            w = next(successors, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return sorted(found)


def circles(graph: Graph, component: list[str]) -> list[list[str]]:
    """Import circles (a → … → a, each a shortest one) that pass through every module of a component."""
    found: list[list[str]] = []
    for first in component:
        if any(first in circle for circle in found):
            continue
        paths, frontier, circle = {first: [first]}, [first], None
        while circle is None and frontier:  # breadth first, inside the component
            following = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w == first and circle is None:
                        circle = paths[v] + [first]
                    elif w in component and w not in paths:
                        paths[w] = paths[v] + [w]
                        following.append(w)
            frontier = following
        if circle is None:
            raise ValueError(f"{first} is on no circle of {', '.join(component)}: not a strongly connected component")
        found.append(circle)
    return found


def describe(graph: Graph, modules: dict[str, Path], component: list[str], root: Path = ROOT) -> str:
    """The component's modules, and its circles with where each import is written."""
    lines = [f"among {', '.join(component)}:"]
    for circle in circles(graph, component):
        where = (f"{modules[a].relative_to(root).as_posix()}:{graph[a][b]}" for a, b in zip(circle, circle[1:]))
        lines += ["    " + " → ".join(circle), "        imported at " + ", ".join(where)]
    return "\n".join(lines)


def test_no_module_imports_a_module_that_imports_it_back():
    modules = package_modules(ROOT)
    graph = import_graph(modules)
    found = circular_components(graph)
    assert not found, "import circles:\n" + "\n".join(describe(graph, modules, component) for component in found)


def test_the_graph_holds_every_kind_of_import_the_package_uses():
    """The graph is read as Python imports: control/ is zoomvs.control; a function's import, an import
    under TYPE_CHECKING and ``from ..x import y`` from a subpackage are edges."""
    modules = package_modules(ROOT)
    assert modules["zoomvs.control.qp"] == ROOT / "control" / "qp.py"
    assert modules["zoomvs.experiments"] == ROOT / "experiments" / "__init__.py"
    assert "zoomvs.robots" in modules and "zoomvs.sweep.run" in modules
    graph = import_graph(modules)
    assert "zoomvs.simulation" in graph["zoomvs.cli"]  # inside cmd_run
    assert "zoomvs.scenario" in graph["zoomvs.servo"]  # under TYPE_CHECKING
    assert "zoomvs.errors" in graph["zoomvs.spaces.subset"]  # from ..errors import GeometryError
    assert "zoomvs.control" in graph["zoomvs.simulation"]  # from .control import QPError, StepInput
    assert "zoomvs.control.gain" in graph["zoomvs.config"]  # from .control.gain import gain_setting


def _package(tmp_path: Path, files: dict[str, str]) -> dict[str, Path]:
    (tmp_path / "pyproject.toml").write_text('[tool.setuptools]\npackage-dir = { "pkg" = "pkg", "pkg.ctl" = "ctl" }\n')
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return package_modules(tmp_path)


def test_a_lazy_import_that_closes_a_circle_is_found(tmp_path):
    modules = _package(tmp_path, {
        "pkg/__init__.py": "", "pkg/a.py": "from .b import f\n",
        "pkg/b.py": "import numpy\n\ndef f():\n    from . import a\n    return a\n",
        "pkg/c.py": "from .a import f\n", "ctl/__init__.py": "", "ctl/law.py": "from ..c import f\n"})
    graph = import_graph(modules)
    assert graph["pkg.ctl.law"] == {"pkg.c": 1}
    assert circular_components(graph) == [["pkg.a", "pkg.b"]]
    assert describe(graph, modules, ["pkg.a", "pkg.b"], tmp_path) == (
        "among pkg.a, pkg.b:\n    pkg.a → pkg.b → pkg.a\n        imported at pkg/a.py:1, pkg/b.py:4")


def test_a_circle_through_a_package_init_and_an_absolute_import_is_found(tmp_path):
    modules = _package(tmp_path, {
        "pkg/__init__.py": "from .x import X\n", "pkg/x.py": "import pkg.ctl.law\nX = 1\n",
        "ctl/__init__.py": "", "ctl/law.py": "from pkg import X\n", "pkg/free.py": "from pkg.x import X\n"})
    graph = import_graph(modules)
    assert graph["pkg.ctl.law"] == {"pkg": 1}  # X is a name of pkg, not a submodule
    assert circular_components(graph) == [["pkg", "pkg.ctl.law", "pkg.x"]]
    assert circles(graph, ["pkg", "pkg.ctl.law", "pkg.x"]) == [["pkg", "pkg.x", "pkg.ctl.law", "pkg"]]


def test_every_module_of_a_component_is_on_a_reported_circle(tmp_path):
    """Two circles through one hub (the shape this package had: runlog ⇄ simulation ⇄ servo)."""
    modules = _package(tmp_path, {"pkg/__init__.py": "", "pkg/hub.py": "from . import left, right\n",
                                  "pkg/left.py": "from .hub import run\n", "pkg/right.py": "from . import hub\n",
                                  "ctl/__init__.py": ""})
    graph = import_graph(modules)
    component = ["pkg.hub", "pkg.left", "pkg.right"]
    assert circular_components(graph) == [component]
    assert circles(graph, component) == [["pkg.hub", "pkg.left", "pkg.hub"], ["pkg.right", "pkg.hub", "pkg.right"]]
