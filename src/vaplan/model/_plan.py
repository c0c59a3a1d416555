"""What a plan (the set of subtasks run autonomously) means for a task's nodes."""

from __future__ import annotations

from collections.abc import Iterable

from vaplan.model._task import AUTONOMOUS, FIXED, MANUAL, Task

__all__ = ["modes_for_plan"]


def modes_for_plan(task: Task, plan: Iterable[str]) -> dict[str, str]:
    """Node id -> mode name under ``plan``.

    Switchable nodes are autonomous iff their subtask is in the plan, fixed steps ``fixed``,
    single-mode nodes their only mode. Goals are left out.

    Parameters
    ----------
    task : Task
        The task.
    plan : iterable of str
        The autonomous subtasks.

    Returns
    -------
    dict of str to str
        The mode each non-goal node runs.
    """
    auto = set(plan)
    out: dict[str, str] = {}
    for nid, n in task.nodes.items():
        if n.is_goal:
            continue
        if n.kind == "fixed":
            out[nid] = FIXED
        elif n.switchable:
            out[nid] = AUTONOMOUS if n.subtask in auto else MANUAL
        else:
            out[nid] = next(iter(n.modes))
    return out
