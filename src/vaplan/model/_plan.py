"""What a plan (the set of subtasks run autonomously) means for a task's nodes."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from vaplan.model._task import AUTONOMOUS, FIXED, MANUAL, Task

__all__ = ["modes_for_plan"]


def modes_for_plan(task: Task, plan: Iterable[str] | Mapping[str, str]) -> dict[str, str]:
    """Node id -> mode name under ``plan``.

    Switchable nodes are autonomous iff their subtask is in the plan, fixed steps ``fixed``,
    single-mode nodes their only mode. Goals are left out. A modes plan (subtask -> mode) and a task
    with modes of its own resolve each node by :func:`vaplan.model.resolve` (the nearest degree).

    Parameters
    ----------
    task : Task
        The task.
    plan : iterable of str, or mapping of str to str
        The autonomous subtasks, or a modes plan.

    Returns
    -------
    dict of str to str
        The mode each non-goal node runs.
    """
    if isinstance(plan, Mapping) or task.multimode:
        from vaplan.model._modes import modes_of_autonomous, node_modes

        return node_modes(task, plan if isinstance(plan, Mapping) else modes_of_autonomous(task, plan))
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
