"""The API pages of the documentation site (docs/api/, generated output; ``make docs``).

One page per package of :data:`PACKAGES`, written from each package's ``__all__``: every public
class and function is documented once, under the most specific package that defines and exports it,
and listed in the summary table of every package that exports it (``vaplan.Task`` links to
``vaplan.model.Task``). Public submodules (no leading underscore in the path) get a section with
their docstring and the names only they export. Data (constants) are documented under each package
that exports them.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import sys

#: The packages of the API reference, in the order of its index.
PACKAGES = [
    "vaplan", "vaplan.errors", "vaplan.model", "vaplan.engine", "vaplan.planners", "vaplan.analysis",
    "vaplan.data", "vaplan.runtime", "vaplan.export", "vaplan.sim", "vaplan.parallel", "vaplan.vision",
    "vaplan.control", "vaplan.rosfuse", "vaplan.ros", "vaplan.study", "vaplan.web", "vaplan.plots", "vaplan.testing",
]


def public(name: str) -> bool:
    return not any(part.startswith("_") for part in name.split("."))


def submodules(package: str) -> list[str]:
    mod = importlib.import_module(package)
    if not hasattr(mod, "__path__"):
        return []
    names = [info.name for info in pkgutil.walk_packages(mod.__path__, package + ".")]
    return sorted(n for n in names if public(n) and n not in PACKAGES)


def is_code(obj: object) -> bool:
    return inspect.isclass(obj) or inspect.isroutine(obj) or hasattr(obj, "py_func")  # numba


def kind(obj: object) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    return "autofunction" if is_code(obj) else "autodata"


def plan() -> tuple[dict[str, list[str]], dict[str, list[tuple[str, str]]], dict[int, str]]:
    """The API's layout: each module's exported names, what it documents itself, and the documented
    full name of every class and function (by identity)."""
    modules = list(PACKAGES)
    for p in PACKAGES[1:]:
        modules += submodules(p)
    exports = {m: list(getattr(importlib.import_module(m), "__all__", [])) for m in modules}
    home: dict[int, str] = {}  # id(obj) -> "module.name"
    keep: list[object] = []  # the objects whose ids the map holds
    documents: dict[str, list[tuple[str, str]]] = {m: [] for m in modules}

    def candidates(obj: object) -> list[str]:
        defined = getattr(obj, "__module__", "") or ""
        inside = [m for m in PACKAGES if defined == m or defined.startswith(m + ".")]
        return sorted(inside, key=len, reverse=True)

    for m in modules:  # packages first: a name is documented where it is most public
        mod = importlib.import_module(m)
        for name in exports[m]:
            obj = getattr(mod, name)
            if not is_code(obj):
                documents[m].append((name, "autodata"))
                continue
            if id(obj) in home:
                continue
            where = next((c for c in candidates(obj) if name in exports[c]
                          and getattr(importlib.import_module(c), name) is obj), m)
            home[id(obj)] = f"{where}.{name}"
            keep.append(obj)
            documents[where].append((name, kind(obj)))
    KEEP.extend(keep)
    return exports, documents, home


KEEP: list[object] = []


def title(text: str, char: str) -> str:
    return f"{text}\n{char * len(text)}\n"


def page(package: str, exports, documents, home) -> str:
    mod = importlib.import_module(package)
    out = [title(f"``{package}``", "="), f".. automodule:: {package}\n   :no-members:\n"]

    def table(module: str) -> list[str]:
        names = exports[module]
        if not names:
            return []
        m = importlib.import_module(module)
        rows = []
        for name in names:
            obj = getattr(m, name)
            full = home.get(id(obj), f"{module}.{name}") if is_code(obj) else f"{module}.{name}"
            rows.append(f"   ~{full}")
        return [".. rubric:: Exports\n", ".. currentmodule:: None\n", ".. autosummary::\n   :nosignatures:\n\n" + "\n".join(rows) + "\n"]

    def entries(module: str) -> list[str]:
        items = documents[module]
        if not items:
            return []
        lines = [f".. currentmodule:: {module}\n"]
        lines += [f".. {kind}:: {name}\n" for name, kind in items]
        return lines

    out += table(package) + entries(package)
    subs = [s for s in submodules(package)] if hasattr(mod, "__path__") and package != "vaplan" else []
    if subs:
        out.append(title("Submodules", "-"))
        for s in subs:
            out.append(title(f"``{s}``", "~"))
            parent, leaf = s.rsplit(".", 1)
            shadowed = getattr(importlib.import_module(parent), leaf, None) is not sys.modules[s]
            # a submodule named like a function its package exports: the function keeps the name
            out.append(f".. automodule:: {s}\n   :no-members:\n" + ("   :no-index:\n" if shadowed else ""))
            out += entries(s)
    return "\n".join(out)


def write_api(directory: str) -> dict[int, str]:
    """Write docs/api/: an index and one page per package (only files whose text changed)."""
    exports, documents, home = plan()
    os.makedirs(directory, exist_ok=True)
    pages = {"index": title("API reference", "=") + (
        "\nThe public names of each package (its ``__all__``), from their numpydoc docstrings. A name "
        "exported by several packages is documented once, where it is defined, and linked from the "
        "others.\n\n.. toctree::\n   :maxdepth: 1\n\n" + "".join(f"   {p}\n" for p in PACKAGES))}
    for p in PACKAGES:
        pages[p] = page(p, exports, documents, home)
    for name, text in pages.items():
        path = os.path.join(directory, name + ".rst")
        old = open(path, encoding="utf-8").read() if os.path.exists(path) else None
        if old != text:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text)
    for stale in set(os.listdir(directory)) - {n + ".rst" for n in pages}:
        os.remove(os.path.join(directory, stale))
    return home


def lookup(path: str):
    """The object a dotted path names, as attribute access sees it (``vaplan.planners.optimum`` is
    the function the package exports, not its submodule of that name), else as an import sees it
    (``vaplan.planners.vap.chain``: the submodule behind the function ``vap``), or ``None``."""
    parts = path.split(".")
    try:
        obj = importlib.import_module(parts[0])
    except ImportError:
        return None
    for i, part in enumerate(parts[1:], 2):
        if hasattr(obj, part):
            obj = getattr(obj, part)
            continue
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            return _imported(parts)
    return obj


def _imported(parts: list[str]):
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None
