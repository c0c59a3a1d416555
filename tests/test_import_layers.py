"""The import direction of the packages of vaplan: an ``ast`` import graph over src/vaplan.

Every top-level unit of the package (a subpackage, a module such as ``parallel.py``, or ``vaplan``
itself, the ``__init__`` that re-exports the core) sits in one layer of :data:`LAYERS`, lowest first.

- A module-level import goes to a lower layer, or stays inside its own unit. Two units of one layer
  are independent: neither imports the other at module level.
- A function-level (lazy) import may go anywhere. It runs when the function is called, not when
  the module is imported, so it decides neither the import order nor what ``import vaplan.x`` costs:
  it is how optional extras and heavy parts are loaded on first use. An import under ``if
  TYPE_CHECKING:`` never runs at all and is treated the same way.
- No package cycle, lazy imports and ``TYPE_CHECKING`` imports included: a cycle through a lazy import
  still ties two packages so that neither can be read, tested or moved without the other.

The README's Design section states the same order (checked below).
"""

from __future__ import annotations

import ast
import pathlib
from collections import defaultdict
from dataclasses import dataclass

ROOT = pathlib.Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "vaplan"

#: Lowest first. ``vaplan`` is the package's ``__init__`` (the public API over model, engine and
#: planners; the rest of its names load lazily).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors",),
    ("_checks", "_files", "_json", "_process", "_text", "_urls"),
    ("model", "vision", "control", "rosfuse", "plots", "parallel"),
    ("engine", "testing"),
    ("planners",),
    ("vaplan",),
    ("data",),
    ("analysis",),
    ("runtime",),
    ("export", "sim", "ros"),
    ("study",),
    ("web",),
    ("cli",),
    ("__main__",),
)

#: Modules that belong to another unit, each: why they are separate files.
PART_OF: dict[str, tuple[str, str]] = {}

#: Known violations, each (importing unit, imported unit): why. Empty it as they are fixed; an entry
#: that no longer occurs fails the test, so the list never outlives its reason.
KNOWN: dict[tuple[str, str], str] = {}


@dataclass(frozen=True)
class Import:
    """One import statement of vaplan code: where it is, what it imports, and whether it runs when
    its module is imported (``eager``)."""

    module: str
    line: int
    target: str
    eager: bool

    @property
    def edge(self) -> tuple[str, str]:
        return unit(self.module), unit(self.target)

    def __str__(self) -> str:
        return f"{self.module}:{self.line} imports {self.target}{'' if self.eager else ' (lazily)'}"


def module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def unit(module: str) -> str:
    """``vaplan.engine._loops`` -> ``engine``; ``vaplan`` -> ``vaplan``; a module of :data:`PART_OF`
    -> the unit it belongs to."""
    parts = module.split(".")
    if len(parts) == 1:
        return parts[0]
    return PART_OF[parts[1]][0] if parts[1] in PART_OF else parts[1]


def _sources() -> dict[str, pathlib.Path]:
    return {module_name(p): p for p in SRC.rglob("*.py") if "examples" not in p.relative_to(SRC).parts}


def _statements(body: list[ast.stmt], eager: bool):
    """(import statement, eager) for every import in ``body``: eager unless inside a function or an
    ``if TYPE_CHECKING:`` block (class bodies, ``try`` and other ``if`` blocks run at import)."""
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node, eager
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield from _statements(node.body, False)
        elif isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from _statements(node.body, False)
            yield from _statements(node.orelse, eager)
        else:
            for field in ("body", "orelse", "finalbody", "handlers", "cases"):
                block = getattr(node, field, None)
                if isinstance(block, list):
                    yield from _statements([b for b in block if isinstance(b, ast.AST)], eager)


def imports() -> list[Import]:
    """Every import of a vaplan module by a vaplan module (``from vaplan import x`` of a submodule
    ``x`` imports ``vaplan.x``; of any other name, the ``vaplan`` package itself)."""
    sources = _sources()
    out = []
    for name, path in sources.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        tree = ast.parse(path.read_text(), filename=str(path))
        for node, eager in _statements(tree.body, True):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in sources else base for a in node.names]
            out += [Import(name, node.lineno, t, eager) for t in targets if t.split(".")[0] == "vaplan"]
    return out


def _layer_of() -> dict[str, int]:
    return {u: i for i, layer in enumerate(LAYERS) for u in layer}


def _cycles(edges: set[tuple[str, str]]) -> list[list[str]]:
    """The strongly connected components of more than one unit (Tarjan)."""
    graph = defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _cross_unit() -> list[Import]:
    return [i for i in imports() if i.edge[0] != i.edge[1]]


def test_every_unit_has_a_layer():
    units = {unit(m) for m in _sources()}
    placed = [u for layer in LAYERS for u in layer]
    assert len(placed) == len(set(placed)), "a unit placed twice"
    assert units - set(placed) == set(), "place these in LAYERS (and in the README's Design section)"
    assert set(placed) - units == set(), "LAYERS names units that do not exist"


def test_module_level_imports_go_downwards():
    layer = _layer_of()
    upward = [str(i) for i in _cross_unit()
              if i.eager and i.edge not in KNOWN and layer[i.edge[1]] >= layer[i.edge[0]]]
    assert upward == [], "module-level imports that go upward or sideways:\n" + "\n".join(upward)


def test_no_package_cycles():
    found = _cycles({i.edge for i in _cross_unit()} - set(KNOWN))
    where = {}
    for i in _cross_unit():
        where.setdefault(i.edge, str(i))
    detail = [" -> ".join(c) + ": " + "; ".join(where[e] for e in sorted(where) if e[0] in c and e[1] in c)
              for c in found]
    assert found == [], "package cycles:\n" + "\n".join(detail)


def test_known_violations_still_occur():
    """Each entry of KNOWN is an import that happens and breaks a rule: it closes a cycle, or it is a
    module-level import upward."""
    cross = _cross_unit()
    edges = {i.edge for i in cross}
    gone = [f"{a} -> {b}" for a, b in KNOWN if (a, b) not in edges]
    assert gone == [], f"fixed: remove from KNOWN: {gone}"
    layer, cycles = _layer_of(), _cycles(edges)
    for a, b in KNOWN:
        on_cycle = any(a in c and b in c for c in cycles)
        eager_up = any(i.edge == (a, b) and i.eager for i in cross) and layer[b] >= layer[a]
        assert on_cycle or eager_up, f"{a} -> {b} breaks no rule: remove it from KNOWN"


def test_the_readme_states_the_layer_order():
    text = (ROOT / "README.md").read_text()
    design = text[text.index("## Design"):]
    design = design[: design.index("\n## ", 1)]
    order = " -> ".join("/".join(f"`{u}`" for u in layer) for layer in LAYERS)
    assert order in " ".join(design.split()), f"the Design section should state: {order}"


def test_the_graph_sees_lazy_and_module_level_imports():
    """The parser itself: a known module-level import and a known lazy one are found as such."""
    found = {(i.module, i.target, i.eager) for i in imports()}
    assert ("vaplan.planners.optimum", "vaplan.engine", True) in found
    assert any(m == "vaplan" and t.startswith("vaplan.analysis") and not eager for m, t, eager in found)
