"""The task-graph model: frozen dataclasses, the ``vaplan/1`` reader, validator and writer."""

from __future__ import annotations

import math
import os

from vaplan.errors import TaskFormatError
from vaplan.model._contexts import DEFAULT_CONTEXT, in_context
from vaplan.model._ending import (
    ENUMERATE_MAX,
    Trap,
    ending_nodes,
    never_ending_loops,
    refuse_never_ending_loops,
    trapped_plan,
    trapping_loops,
)
from vaplan.model._given import given_parameters
from vaplan.model._modes import (
    check_modes_plan,
    choices,
    fixed_view,
    lowest_mode,
    modes_of_autonomous,
    node_modes,
    plan_autonomous,
    resolve,
    top_mode,
    two_mode_view,
)
from vaplan.model._plan import modes_for_plan
from vaplan.model._read import (
    MAX_FILE_BYTES,
    MAX_YAML_BYTES,
    MAX_YAML_EVENTS,
    parse_text,
    read_document,
)
from vaplan.model._row_columns import ROW_COLUMNS, ROW_OPTIONAL, ROW_REQUIRED
from vaplan.model._row_modes import HOLD, NOT_EXECUTIONS, RECOVERY, ROW_MODES
from vaplan.model._schema import json_schema
from vaplan.model._task import (
    AUTONOMOUS,
    DEFAULT_MODES,
    FIXED,
    MANUAL,
    Context,
    Group,
    Mode,
    Node,
    Outcome,
    Task,
    check_parameter,
)
from vaplan.model._validate import ANNOTATIONS, FORMAT, SCHEMA, lint, validate
from vaplan.model._write import dump_task, task_to_dict, write_task

__all__ = [
    "AUTONOMOUS", "MANUAL", "FIXED", "RECOVERY", "HOLD", "ROW_MODES", "NOT_EXECUTIONS", "ROW_COLUMNS", "ROW_REQUIRED", "ROW_OPTIONAL",
    "modes_for_plan", "FORMAT", "SCHEMA", "ANNOTATIONS",
    "MAX_FILE_BYTES", "MAX_YAML_BYTES", "MAX_YAML_EVENTS",
    "Outcome", "Group", "Mode", "Node", "Task", "Context", "DEFAULT_MODES",
    "resolve", "choices", "lowest_mode", "top_mode", "node_modes", "two_mode_view", "fixed_view",
    "modes_of_autonomous", "check_modes_plan", "plan_autonomous", "in_context", "DEFAULT_CONTEXT",
    "load_task", "parse_task", "loads_task", "lint", "task_to_dict", "dump_task", "write_task", "json_schema",
    "ending_nodes", "never_ending_loops", "refuse_never_ending_loops", "trapped_plan", "trapping_loops", "Trap",
    "ENUMERATE_MAX",
    "given_parameters", "check_parameter",
]


def load_task(path: str | os.PathLike, *, warn: bool = True) -> Task:
    """Load and validate a ``vaplan/1`` task file (YAML 1.2; JSON when it ends in ``.json``; the
    binary ``.vaplan.npz`` form when it ends in ``.npz``).

    Parameters
    ----------
    path : str or os.PathLike
        The task file; a name ending in ``.json`` is read as JSON, one ending in ``.npz`` as the
        binary form (:mod:`vaplan.model._npz`, written by ``vaplan convert``), anything else as YAML.
    warn : bool, default True
        Emit :class:`vaplan.errors.VaplanWarning` about unreachable nodes and unused subtasks.

    Returns
    -------
    Task
        The frozen, validated task graph.

    Raises
    ------
    vaplan.errors.TaskFormatError
        Naming the file and the key path of every problem (the first, and how many more).

    Examples
    --------
    >>> import vaplan, pathlib
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> task.switchable[:2]
    ('P1', 'P2')
    """
    source = os.fspath(path)
    if source.lower().endswith(".npz"):
        from vaplan.model._npz import read_npz

        return _finite_costs(read_npz(source, source=source, warn=warn, stacklevel=3), source)
    if source.lower().endswith(".json"):
        data = _json_bytes(source)
        if data is not None:
            from vaplan.model._fast import fast_load_json

            task = fast_load_json(data, source=source, warn=warn, stacklevel=3)
            if task is not None:
                return _finite_costs(task, source)
    return _finite_costs(validate(read_document(path, source=source), source=source, warn=warn), source)


def _finite_costs(task: Task, source: str | None) -> Task:
    """Refuse a task whose costs add up past the largest float: its expected costs could overflow
    to infinity (each E is at most the sum of the costs on its paths in an acyclic task)."""
    if not math.isfinite(task.total_cost):
        path, value = max(((k, v) for k, v in task.parameters() if not k.endswith(".p")), key=lambda kv: kv[1])
        raise TaskFormatError(f"the costs add up past the largest float ({value:.4g} at {path}), so expected "
                              "costs would overflow to infinity: use a larger cost unit", source=source)
    return task


def _json_bytes(path: str) -> bytes | None:
    """The bytes of a JSON file for the fast reader, or ``None`` (too small to be worth the compiled
    reader's start-up, or the slow reader reports why)."""
    from vaplan.model import _fast

    try:
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES or size < _fast.MIN_BYTES:
            return None
        with open(path, "rb") as fh:
            return fh.read()
    except OSError:
        return None


def loads_task(text: str, *, source: str = "<string>", fmt: str = "yaml", warn: bool = True,
               deadline: float | None = None) -> Task:
    """Parse and validate a ``vaplan/1`` document held in a string.

    Parameters
    ----------
    text : str
        The document text.
    source : str, default "<string>"
        The name error messages give the document (in place of a file name).
    fmt : {"yaml", "json"}, default "yaml"
        How ``text`` is written.
    warn : bool, default True
        Warn about unreachable nodes and unused subtasks.
    deadline : float, optional
        A :func:`time.monotonic` time at which a YAML parse still running stops with an error
        (a server's bound on an upload; the parse is also capped at
        :data:`~vaplan.model.MAX_YAML_EVENTS` events).

    Returns
    -------
    Task
        The frozen, validated task graph.

    Raises
    ------
    vaplan.errors.TaskFormatError
        Naming ``source`` and the key path of every problem (the first, and how many more).

    Examples
    --------
    >>> from vaplan.model import dump_task, loads_task
    >>> from vaplan.testing import toy_task
    >>> loads_task(dump_task(toy_task())).switchable
    ('locate', 'grasp')
    """
    from vaplan.model import _fast

    if fmt == "json" and _fast.MIN_BYTES <= len(text) <= MAX_FILE_BYTES and not text.startswith("\ufeff"):
        try:
            data = text.encode("utf-8")
        except UnicodeEncodeError:
            data = None
        if data is not None:
            from vaplan.model._fast import fast_load_json

            task = fast_load_json(data, source=source, warn=warn, stacklevel=3)
            if task is not None:
                return _finite_costs(task, source)
    doc = parse_text(text, source=source, fmt=fmt, deadline=deadline)
    return _finite_costs(validate(doc, source=source, warn=warn), source)


def parse_task(doc: dict, *, source: str | None = "<dict>", warn: bool = True) -> Task:
    """Validate an already-parsed mapping (e.g. from :func:`task_to_dict`) into a task.

    Parameters
    ----------
    doc : dict
        A ``vaplan/1`` document as plain Python data.
    source : str or None, default "<dict>"
        The name error messages give the document (and the task's ``source``).
    warn : bool, default True
        Warn about unreachable nodes and unused subtasks.

    Returns
    -------
    Task
        The frozen, validated task graph.

    Raises
    ------
    vaplan.errors.TaskFormatError
        Naming ``source`` and the key path of every problem (the first, and how many more).

    Examples
    --------
    >>> from vaplan.model import parse_task, task_to_dict
    >>> from vaplan.testing import toy_task
    >>> parse_task(task_to_dict(toy_task())).switchable
    ('locate', 'grasp')
    """
    return _finite_costs(validate(doc, source=source, warn=warn), source)
