"""The API reference's pages (docs/apigen.py, built by ``make docs``) cover the public API: every
name a documented package exports is in its page's table, and documented exactly once under a path
that imports as the same object. The site itself is built by ``make docs`` (CI), not here."""

from __future__ import annotations

import importlib
import pathlib
import pkgutil
import re
import sys

import vaplan

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"
sys.path.insert(0, str(DOCS))
import apigen  # noqa: E402

DIRECTIVE = re.compile(r"^\.\. (auto\w+|currentmodule):: (\S+)")


def _pages(directory: pathlib.Path) -> tuple[list[str], dict[str, list[str]]]:
    """The full names of the ``auto*`` entries on all pages, and each page's table rows."""
    documented: list[str] = []
    tables: dict[str, list[str]] = {}
    for page in sorted(directory.glob("*.rst")):
        current = None
        rows = tables.setdefault(page.stem, [])
        for line in page.read_text(encoding="utf-8").splitlines():
            m = DIRECTIVE.match(line)
            if m and m.group(1) == "currentmodule":
                current = m.group(2)
            elif m and m.group(1) not in ("automodule", "autosummary"):
                documented.append(f"{current}.{m.group(2)}")
            elif line.startswith("   ~"):
                rows.append(line.strip()[1:])
    return documented, tables


def test_every_exported_name_is_documented_once(tmp_path):
    apigen.write_api(str(tmp_path))
    documented, tables = _pages(tmp_path)
    assert len(documented) == len(set(documented)), sorted(n for n in documented if documented.count(n) > 1)
    checked = 0
    for package in apigen.PACKAGES:
        mod = importlib.import_module(package)
        for name in getattr(mod, "__all__", ()):
            rows = [r for r in tables[package] if r.rsplit(".", 1)[1] == name]
            assert len(rows) == 1, (package, name, rows)
            assert rows[0] in documented, (package, name, rows[0])
            assert apigen.lookup(rows[0]) is getattr(mod, name), (package, name, rows[0])
            checked += 1
    assert checked > 250  # the packages' __all__ together (297 names)


def test_top_level_names_are_on_the_vaplan_page(tmp_path):
    apigen.write_api(str(tmp_path))
    _, tables = _pages(tmp_path)
    listed = {row.rsplit(".", 1)[1] for row in tables["vaplan"]}
    assert listed == set(vaplan.__all__)
    assert "vaplan.model.Task" in tables["vaplan"] and "vaplan.analysis.OnlinePlanner" in tables["vaplan"]


def test_every_public_package_is_in_the_reference():
    """A new public package (or top-level module) with an ``__all__`` is added to the API pages."""
    missing = []
    for info in pkgutil.iter_modules(vaplan.__path__, "vaplan."):
        if apigen.public(info.name) and info.name not in apigen.PACKAGES:
            mod = importlib.import_module(info.name)
            if hasattr(mod, "__all__"):
                missing.append(info.name)
    assert missing == []
