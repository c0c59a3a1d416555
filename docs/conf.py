"""Sphinx configuration of vaplan's documentation site (``make docs``): the guides in docs/*.md
(MyST) and the API reference built from the numpydoc docstrings (autodoc + autosummary + numpydoc).

The API pages (docs/api/, generated output) are written by docs/apigen.py from each package's
``__all__`` before the build reads its sources.

Warnings are errors (``-W``) and every cross-reference into vaplan must name something that exists
(``nitpicky``): a docstring naming a function that is gone, or a guide linking a page that is gone,
fails the build. A reference links where its object is documented; one to an internal name (in no
``__all__``) is checked but stays plain text. References to other projects (numpy, the standard library, ...) are not checked: the build is offline,
with no intersphinx inventories.
"""

from __future__ import annotations

import inspect
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src"))
sys.path.insert(0, HERE)

import apigen  # noqa: E402  (docs/apigen.py: the API pages)

import vaplan  # noqa: E402

project = "vaplan"
author = "vaplan developers"
copyright = "vaplan developers, BSD-3-Clause"
release = version = vaplan.__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "numpydoc", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
myst_heading_anchors = 3
html_theme = "alabaster"
html_title = f"vaplan {release}"

nitpicky = True
# names outside vaplan are not documented here (no network for intersphinx)
nitpick_ignore_regex = [(r"py:.*", r"(?!vaplan(\.|$)).*")]
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
autosummary_generate = False
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True}  # a key set to False would still switch its flag on
autodoc_typehints = "signature"
autodoc_typehints_format = "short"

HOME = apigen.write_api(os.path.join(HERE, "api"))


def _resolve_by_object(app, env, node, contnode):
    """A reference into vaplan that names an object by another path (a private module in a type
    hint, a re-export, a name imported into the module that mentions it, a member of such a class)
    resolves to where that object is documented. A reference to a name that exists but is in no
    ``__all__`` (a private module, an internal helper) stays plain text; one that names nothing
    still fails the build."""
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    context = node.get("py:module") or ""
    for path in [target] + ([f"{context}.{target}"] if context else []):
        if not path.startswith("vaplan"):
            continue
        parts = path.split(".")
        for cut in range(len(parts), 0, -1):
            obj = apigen.lookup(".".join(parts[:cut]))
            if obj is not None and id(obj) in HOME:
                full = ".".join([HOME[id(obj)], *parts[cut:]])
                if full == target:
                    break
                py = env.get_domain("py")
                found = py.resolve_xref(env, node["refdoc"], app.builder, node["reftype"], full, node, contnode)
                if found is not None:
                    return found
                break
        if apigen.lookup(path) is not None:
            return contnode
    return None


def _data_docstring(app, what, name, obj, options, lines):
    """A data item's docstring is its own (a ``#:`` comment), never that of its type."""
    own = inspect.getdoc(type(obj))
    if what == "data" and lines and own and "\n".join(lines).strip() == own.strip():
        lines.clear()


def _class_types(app, what, name, obj, options, signature, return_annotation):
    """A class's signature (a dataclass' ``__init__``) shows ``~collections.abc.Mapping`` with its
    tilde, where a function's shows ``Mapping``: there, a vaplan type is written by the name it is
    documented under (``vaplan.sim.TrialState``), another project's by its last name (``Mapping``)."""
    if what not in ("class", "exception"):
        return None

    def name_of(m):
        path = m.group(1)
        if path.split(".")[0] != "vaplan":
            return path.rsplit(".", 1)[-1]
        obj = apigen.lookup(path)
        return HOME.get(id(obj), path) if obj is not None else path

    def short(text):
        return re.sub(r"~((?:\w+\.)+\w+)", name_of, text) if text else text
    return short(signature), short(return_annotation)


def _readme_links(app, docname, source):
    """The guides link the README by its repository path (``../README.md``); in the site that is
    the page ``readme``."""
    source[0] = source[0].replace("](../README.md", "](readme.md")


def setup(app):
    app.connect("missing-reference", _resolve_by_object)
    app.connect("autodoc-process-docstring", _data_docstring, priority=100)  # before numpydoc
    app.connect("autodoc-process-signature", _class_types)
    app.connect("source-read", _readme_links)
