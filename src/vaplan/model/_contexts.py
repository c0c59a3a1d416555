"""A task's scenes: ``contexts:`` (name -> probability and parameter changes) and the task in one.

The file's own values are the context called ``default`` unless a context is named so.
"""

from __future__ import annotations

from vaplan.errors import PlanError
from vaplan.model._task import Task

__all__ = ["in_context", "DEFAULT_CONTEXT"]

DEFAULT_CONTEXT = "default"


def in_context(task: Task, name: str) -> Task:
    """The task with the parameters of context ``name`` (:meth:`Task.with_values` of its changes).

    Parameters
    ----------
    task : Task
        The task.
    name : str
        One of ``task.contexts``, or ``default`` (the file's own values, unless a context is named so).

    Returns
    -------
    Task
        The task under the context.

    Raises
    ------
    vaplan.errors.PlanError
        For a name that is not a context (naming the nearest).

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.model import in_context
    >>> t = vaplan.loads_task('''
    ... name: glare
    ... contexts: {clear: {p: 0.7}, glare: {p: 0.3, changes: {'nodes.a.autonomous.next[0].p': 0.4}}}
    ... start: a
    ... subtasks: {P1: detect}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 0.9}], failure_cost: 20},
    ...       manual: {cost: 5, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> in_context(t, "glare").get("nodes.a.autonomous.next[0].p")
    0.4
    """
    ctx = task.contexts.get(name)
    if ctx is None:
        if name == DEFAULT_CONTEXT:
            return task
        from vaplan._checks import did_you_mean

        known = [*task.contexts, DEFAULT_CONTEXT]
        raise PlanError(f"unknown context {name!r}{did_you_mean(str(name), known)} (contexts: {', '.join(known)})")
    return task.with_values(ctx.changes) if ctx.changes else task
