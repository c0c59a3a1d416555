"""py_trees integration: a behaviour per subtask whose child is the autonomous or the manual
behaviour as the current plan says, re-reading the plan on every tick (needs ``vaplan[bt]``).

The plan source is anything that says which subtasks run autonomously *now*: a policy (its
``plan``), an :class:`~vaplan.runtime.Executive` (its policy's plan), a mutable set, or a callable
returning an iterable of subtask ids. Change it between ticks -- an operator raising A_L, the
adaptive policy re-planning -- and the next tick follows; a child running under the old choice is
stopped (``INVALID``) first.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

from vaplan.errors import PlanError, require
from vaplan.model import Task

__all__ = ["PlanSwitch", "plan_reader", "task_sequence"]

py_trees: Any = require("py_trees", "bt")  # an optional extra: its classes are untyped here


def plan_reader(source: Any) -> Callable[[], frozenset[str]]:
    """A function returning the current autonomous subtasks of ``source`` (see module docstring)."""
    if callable(source) and not hasattr(source, "plan"):
        return lambda: frozenset(source())
    if hasattr(source, "policy"):  # an Executive
        return lambda: frozenset(source.policy.plan)
    if hasattr(source, "plan"):  # a Policy
        return lambda: frozenset(source.plan)
    if isinstance(source, set | frozenset | list | tuple):
        return lambda: frozenset(source)
    raise PlanError(f"cannot read a plan from {type(source).__name__}: give a policy, an executive, a set "
                    "or a callable")


class PlanSwitch(py_trees.composites.Composite):
    """Ticks ``autonomous`` when ``subtask`` is in the plan, else ``manual`` (Alg. 2.1 as a BT node).

    Parameters
    ----------
    subtask : str
    autonomous, manual : py_trees.behaviour.Behaviour
    plan : policy, executive, set or callable
        Re-read on every tick.

    Examples
    --------
    >>> import py_trees
    >>> plan = {"P1"}
    >>> sw = PlanSwitch("P1", py_trees.behaviours.Success("robot"), py_trees.behaviours.Success("human"), plan)
    >>> sw.tick_once(); sw.current_child.name
    'robot'
    >>> plan.clear(); sw.tick_once(); sw.current_child.name
    'human'
    """

    status: Any  # py_trees' Status of this behaviour

    def __init__(self, subtask: str, autonomous, manual, plan: Any, *, name: str | None = None) -> None:
        super().__init__(name=name or subtask, children=[autonomous, manual])
        self.subtask = subtask
        self.read_plan = plan_reader(plan)
        self.chosen: str | None = None

    def tick(self) -> Iterator[Any]:
        Status = py_trees.common.Status
        if self.status != Status.RUNNING:
            self.initialise()
        auto = self.subtask in self.read_plan()
        child, other = (self.children[0], self.children[1]) if auto else (self.children[1], self.children[0])
        self.chosen = "autonomous" if auto else "manual"
        if other.status == Status.RUNNING:
            other.stop(Status.INVALID)
        self.current_child = child
        yield from child.tick()
        status = child.status
        if status in (Status.SUCCESS, Status.FAILURE):
            self.stop(status)
        else:
            self.status = status
        yield self

    def stop(self, new_status=None) -> None:
        Status = py_trees.common.Status
        new_status = Status.INVALID if new_status is None else new_status
        for c in self.children:
            if c.status == Status.RUNNING or (new_status == Status.INVALID and c.status != Status.INVALID):
                c.stop(Status.INVALID)
        py_trees.behaviour.Behaviour.stop(self, new_status)


def task_sequence(task: Task, behaviours: Mapping[str, Any], plan: Any, *, name: str | None = None):
    """A ``Sequence`` (with memory) over a sequential task's chain (:func:`vaplan.planners.vap.chain`):
    a :class:`PlanSwitch` per assignable node from ``behaviours[subtask] = (autonomous, manual)`` and
    ``behaviours[node_id]`` for fixed steps."""
    from vaplan.planners.vap import chain

    children: list[Any] = []
    for nid in chain(task):
        n = task.nodes[nid]
        if n.is_goal:
            continue
        if n.kind == "fixed":
            if nid not in behaviours:
                raise PlanError(f"no behaviour for fixed step {nid!r}")
            children.append(behaviours[nid])
            continue
        s = n.subtask  # an assignable node's, never None
        pair = behaviours.get(s) if s is not None else None
        if s is None or not isinstance(pair, Iterable) or len(tuple(pair)) != 2:
            raise PlanError(f"behaviours[{s!r}] must be an (autonomous, manual) pair")
        a, m = pair
        children.append(PlanSwitch(s, a, m, plan, name=f"{s}: {task.subtasks[s]}"))
    return py_trees.composites.Sequence(name=name or task.name, memory=True, children=children)
