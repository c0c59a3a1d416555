"""Writing a task back to the ``vaplan/1`` format (YAML or JSON)."""

from __future__ import annotations

import io
import json
import os
from typing import Any

from vaplan.model._task import Group, Mode, Node, Outcome, Task

__all__ = ["task_to_dict", "dump_task", "write_task"]


def _outcome(o: Outcome) -> dict:
    d: dict[str, Any] = {"to": o.to, "p": o.p}
    if o.cost:
        d["cost"] = o.cost
    d.update(_notes(o.annotations))
    return d


def _group(g: Group) -> dict:
    d: dict[str, Any] = {"next": [_outcome(o) for o in g.outcomes]}
    if g.failure_cost:
        d["failure_cost"] = g.failure_cost
    if g.failure_to is not None:
        d["failure_to"] = g.failure_to
    d.update(_notes(g.annotations))
    return d


def _mode(m: Mode) -> dict:
    d: dict[str, Any] = {}
    if m.cost:
        d["cost"] = m.cost
    if m.grouped:
        d["groups"] = [_group(g) for g in m.groups]
    else:
        d.update(_group(m.groups[0]))
    d.update(_notes(m.annotations))
    return d


def _node(n: Node) -> dict:
    if n.kind == "goal":
        d: dict[str, Any] = {"goal": True}
    elif n.kind == "fixed":
        d = {"fixed": _mode(n.modes["fixed"])}
    else:
        d = {"subtask": n.subtask}
        for k, m in n.modes.items():
            d[k] = _mode(m)
    d.update(_notes(n.annotations))
    return d


def _notes(notes) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in notes.items()}


def task_to_dict(task: Task) -> dict:
    """The task as a plain ``vaplan/1`` mapping (what :func:`vaplan.load_task` reads back).

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    dict
        Plain dicts, lists, strings and numbers (ready for YAML or JSON).
    """
    d: dict[str, Any] = {"format": "vaplan/1", "name": task.name}
    if task.units is not None:
        d["units"] = task.units
    if task.multimode:
        d["modes"] = {m: float(deg) for m, deg in task.modes.items()}
    if task.contexts:
        d["contexts"] = {name: {"p": c.p, "changes": dict(c.changes)} for name, c in task.contexts.items()}
    d["start"] = task.start
    d["subtasks"] = dict(task.subtasks)
    d["nodes"] = {nid: _node(n) for nid, n in task.nodes.items()}
    d.update(_notes(task.annotations))
    return d


def dump_task(task: Task, *, fmt: str = "yaml", header: str | None = None) -> str:
    """The task as ``vaplan/1`` text.

    Parameters
    ----------
    task : Task
        The task to write.
    fmt : {"yaml", "json"}, default "yaml"
        The output format.
    header : str or None, default None
        In YAML, a leading comment block (one ``#`` line per line of ``header``).

    Returns
    -------
    str
        The document; :func:`loads_task` reads it back to an equal task.

    Examples
    --------
    >>> from vaplan.model import dump_task
    >>> from vaplan.testing import toy_task
    >>> dump_task(toy_task(), fmt="json").startswith("{")
    True
    """
    d = task_to_dict(task)
    if fmt == "json":
        return json.dumps(d, indent=1) + "\n"
    from ruamel.yaml import YAML

    yaml = YAML(typ="safe", pure=True)
    yaml.default_flow_style = None
    yaml.width = 100
    yaml.sort_base_mapping_type_on_output = False  # type: ignore[assignment]  # ruamel declares it None
    buf = io.StringIO()
    if header:
        for line in header.splitlines():
            buf.write(f"# {line}\n" if line else "#\n")
    yaml.dump(d, buf)
    return buf.getvalue()


def write_task(task: Task, path: str | os.PathLike, *, header: str | None = None) -> None:
    """Write ``task`` to ``path`` atomically (JSON when the name ends in ``.json``, the binary
    ``.vaplan.npz`` form when it ends in ``.npz``, else YAML).

    Parameters
    ----------
    task : Task
        The task to write.
    path : str or os.PathLike
        The destination; it is replaced in one rename, never left half written.
    header : str or None, default None
        In YAML, a leading comment block.

    Returns
    -------
    None
    """
    path = os.fspath(path)
    if path.lower().endswith(".npz"):
        from vaplan.model._npz import write_npz

        if task.multimode or task.contexts:
            from vaplan.errors import InputError

            raise InputError("the binary form holds tasks with the modes autonomous and manual and no contexts; "
                             "write .json or .yaml", source=path)

        write_npz(task, path)
        return
    text = dump_task(task, fmt="json" if path.lower().endswith(".json") else "yaml", header=header)
    from vaplan._files import atomic_write

    atomic_write(path, text)
