"""The layers, drawn from the imports: one way only, top to bottom, and no circles.

Every module under the layer folders is parsed (not imported) and every `import` in it
counts, at any depth: a lazy import inside a function is still a dependency. The layers,
lowest first, are base (`runtime/`, `faces/`) < `drivers/` < `processes/` < `app/`
(docs/architecture.md, Layers); a module may import its own layer or a lower one.
`tests/` sits outside the layers and may import anything.
"""

from __future__ import annotations

import ast
from itertools import pairwise
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(60)

ROOT = Path(__file__).resolve().parents[3]
RANK = {"runtime": 0, "faces": 0, "drivers": 1, "processes": 2, "app": 3}


def module_name(path: Path) -> str:
    """`drivers/face/web.py` -> `placemate.drivers.face.web`; a package is its `__init__`."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(["placemate", *parts])


def layer_modules() -> dict[str, Path]:
    modules = {}
    for folder in RANK:
        for path in sorted((ROOT / folder).rglob("*.py")):
            modules[module_name(path)] = path
    return modules


class Imports(ast.NodeVisitor):
    """Every `import` of one module, with its line and whether it is deferred (inside a
    function, or under `if TYPE_CHECKING:`), i.e. not run when the module loads.

    `import a.b` asks for a.b; `from a import b` asks for the submodule a.b if there is one,
    else for a name defined in a: it is kept as (a, [a.b, ...]) and told apart in `imports_of`.
    """

    def __init__(self, package: str) -> None:
        self.package = package
        self.found: list[tuple[str, list[str], int, bool]] = []
        self.depth = 0

    def deferred_block(self, node: ast.AST) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = deferred_block

    def visit_If(self, node: ast.If) -> None:
        if ast.unparse(node.test).split(".")[-1] == "TYPE_CHECKING":
            self.deferred_block(node)
        else:
            self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.found.append((alias.name, [], node.lineno, self.depth > 0))

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = node.module or ""
        if node.level:  # relative: climb from this module's package
            parts = self.package.split(".")
            base = ".".join([*parts[: len(parts) - node.level + 1], *([base] if base else [])])
        names = [f"{base}.{alias.name}" for alias in node.names]
        self.found.append((base, names, node.lineno, self.depth > 0))


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, int, bool]]:
    """The `placemate.*` modules that the imports in `path` name: (module, line, deferred)."""
    visitor = Imports(name if path.name == "__init__.py" else name.rpartition(".")[0])
    visitor.visit(ast.parse(path.read_text(), filename=str(path)))
    found = []
    for base, names, line, deferred in visitor.found:
        submodules = [n for n in names if n in modules]
        targets: list[str | None] = list(submodules)
        if len(submodules) < len(names) or not names:
            targets.append(resolve(base, modules))
        found += [(t, line, deferred) for t in targets if t is not None and t != name]
    return found


def resolve(imported: str, modules: dict[str, Path]) -> str | None:
    """The longest known module that a dotted name starts with, or None outside placemate."""
    parts = imported.split(".")
    while parts:
        if ".".join(parts) in modules:
            return ".".join(parts)
        parts.pop()
    return None


def import_graph(for_circles: bool = False) -> tuple[dict[str, set[str]], dict[tuple[str, str], int]]:
    """Edges between `placemate.*` modules, and the line of the first import behind each.

    With `for_circles` (the graph the circle check uses), a package's deferred imports of its
    own submodules are left out: a driver package's factory imports the chosen driver's module
    only when called, long after the package has loaded, and that module takes its config
    class from the package. The package is the submodule's parent, loaded first in any case,
    so this is no circle.
    """
    modules = layer_modules()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    lines: dict[tuple[str, str], int] = {}
    for name, path in modules.items():
        for target, line, deferred in sorted(imports_of(name, path, modules), key=lambda t: t[1]):
            if for_circles and deferred and target.startswith(name + "."):
                continue
            graph[name].add(target)
            lines.setdefault((name, target), line)
    return graph, lines


def layer_of(module: str) -> str:
    return module.split(".")[1]


def test_every_layer_folder_is_scanned() -> None:
    modules = layer_modules()
    assert {layer_of(m) for m in modules} == set(RANK)
    assert "placemate.runtime.messages" in modules and "placemate.app.cli" in modules


def test_no_module_imports_a_layer_above_its_own() -> None:
    graph, lines = import_graph()
    modules = layer_modules()
    upward = [
        f"{modules[src].relative_to(ROOT)}:{lines[(src, dst)]}: {src} ({layer_of(src)}) imports "
        f"{dst} ({layer_of(dst)})"
        for src, targets in sorted(graph.items())
        for dst in sorted(targets)
        if RANK[layer_of(dst)] > RANK[layer_of(src)]
    ]
    assert not upward, "imports from a higher layer:\n" + "\n".join(upward)


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_one_cycle(graph, set(c)) for c in components]


def _one_cycle(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest path from the component's first module back to itself, inside the component."""
    start = min(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & component):
                if w == start:
                    return paths[v] + [start]
                if w not in paths:
                    paths[w] = paths[v] + [w]
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start}")  # a strongly connected component has one


def test_imports_at_any_depth_and_relative_imports_are_seen(tmp_path: Path) -> None:
    source = tmp_path / "mod.py"
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "import placemate.runtime.bus\n"
        "from placemate.runtime import messages, config\n"
        "from .geometry import Pose\n"
        "if TYPE_CHECKING:\n"
        "    from placemate.faces.draw import FaceParams\n"
        "def later():\n"
        "    from placemate.drivers.arm import make_arm\n"
    )
    modules = {m: Path() for m in ("placemate.runtime", "placemate.runtime.bus", "placemate.runtime.messages",
                                   "placemate.runtime.config", "placemate.runtime.geometry",
                                   "placemate.faces.draw", "placemate.drivers.arm")}
    assert imports_of("placemate.runtime.mod", source, modules) == [
        ("placemate.runtime.bus", 2, False), ("placemate.runtime.messages", 3, False),
        ("placemate.runtime.config", 3, False), ("placemate.runtime.geometry", 4, False),
        ("placemate.faces.draw", 6, True), ("placemate.drivers.arm", 8, True),
    ]


def test_find_cycles_names_the_circle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert find_cycles(graph) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_has_no_circle() -> None:
    graph, lines = import_graph(for_circles=True)
    cycles = find_cycles(graph)
    described = [
        " -> ".join(cycle) + "\n" + "\n".join(
            f"    {a} imports {b} (line {lines[(a, b)]})" for a, b in pairwise(cycle))
        for cycle in cycles
    ]
    assert not cycles, "import circles:\n" + "\n".join(described)
