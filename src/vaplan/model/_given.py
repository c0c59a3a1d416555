"""Which parameters a task file writes out, as opposed to those the format defaults (an outcome's
``cost``, a group's ``failure_cost``, a fixed step's ``cost``: 0 when not written)."""

from __future__ import annotations

import os

from vaplan.model._read import Dup, read_document

__all__ = ["given_parameters"]

_MODES = ("autonomous", "manual", "fixed")


def given_parameters(path: str | os.PathLike) -> frozenset[str]:
    """The key paths (named as :meth:`vaplan.model.Task.parameters` names them) of the numeric
    parameters the file at ``path`` writes; every other parameter of its task took its default.

    Parameters
    ----------
    path : str or os.PathLike
        A ``vaplan/1`` task file (YAML or JSON), assumed valid (load it first).

    Returns
    -------
    frozenset of str
        The paths of the parameters written in the file.

    Examples
    --------
    >>> import pathlib, vaplan
    >>> from vaplan.model import given_parameters
    >>> f = pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml"
    >>> task = vaplan.load_task(f)
    >>> sorted(p for p, _ in task.parameters() if p not in given_parameters(f))[:1]
    ['nodes.S.fixed.failure_cost']
    """
    doc = _plain(read_document(path, source=os.fspath(path)))
    out: set[str] = set()
    for nid, node in (doc.get("nodes") or {}).items():
        for mname in _MODES:
            mode = node.get(mname) if isinstance(node, dict) else None
            if not isinstance(mode, dict):
                continue
            base = f"nodes.{nid}.{mname}"
            if "cost" in mode:
                out.add(f"{base}.cost")
            if isinstance(mode.get("groups"), list):
                for gi, g in enumerate(mode["groups"]):
                    _group(out, f"{base}.groups[{gi}]", g)
            else:
                _group(out, base, mode)
    return frozenset(out)


def _group(out: set[str], base: str, g) -> None:
    if not isinstance(g, dict):
        return
    if "failure_cost" in g:
        out.add(f"{base}.failure_cost")
    for oi, o in enumerate(g.get("next") or ()):
        if isinstance(o, dict):
            out.update(f"{base}.next[{oi}].{k}" for k in ("p", "cost") if k in o)


def _plain(x):
    """The document's mappings as plain dicts (a mapping with a repeated key is a :class:`Dup`)."""
    if isinstance(x, Dup):
        x = x.value
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_plain(v) for v in x]
    return x
