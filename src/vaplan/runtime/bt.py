"""py_trees integration: a behaviour per subtask whose child is the autonomous or the manual
behaviour as the current plan says, re-reading the plan on every tick (needs ``vaplan[bt]``).

The plan source is anything that says which subtasks run autonomously *now*: a policy (its
``plan``), an :class:`~vaplan.runtime.Executive` (its policy's plan), a mutable set, or a callable
returning an iterable of subtask ids. Change it between ticks -- an operator raising A_L, the
adaptive policy re-planning -- and the next tick follows; a child running under the old choice is
stopped (``INVALID``) first.

:func:`task_sequence` runs a chain as the planner prices it: a module's failure does what its
outcome group says (the group the engine follows under the current plan,
:func:`vaplan.engine.chosen_groups`): without ``failure_to`` the sequence fails (an abort); with
``failure_to`` the node itself the module runs again (a retry); with ``failure_to`` the start node
the sequence starts over (a restart). Retries and restarts stop after ``max_attempts`` failure
transitions in all (the executive's ``max_failures``), and the sequence then fails.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

from vaplan._checks import reject
from vaplan.errors import PlanError, require
from vaplan.model import Task

__all__ = ["PlanSwitch", "FailureTransition", "plan_reader", "task_sequence"]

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


class _Run:
    """What one run of a :func:`task_sequence` has done: failure transitions taken, a restart asked."""

    def __init__(self) -> None:
        self.transitions = 0
        self.restart = False


class FailureTransition(py_trees.decorators.Decorator):
    """A module's behaviour whose failure does what its outcome group says (see module docstring).

    Parameters
    ----------
    child : py_trees.behaviour.Behaviour
        The module.
    destination : callable
        Returns ``"abort"``, ``"retry"`` or ``"restart"`` for the group followed now.
    run : object
        The shared state of the sequence's run (transitions taken, a restart asked).
    max_attempts : int
        Failure transitions allowed in the run (-1: unbounded).
    """

    def __init__(self, child, destination: Callable[[], str], run: _Run, max_attempts: int, *, name: str):
        super().__init__(name=name, child=child)
        self.destination, self.run, self.max_attempts = destination, run, max_attempts

    def update(self):
        Status = py_trees.common.Status
        status = self.decorated.status
        if status != Status.FAILURE:
            return status
        where = self.destination()
        if where == "abort" or (self.max_attempts != -1 and self.run.transitions >= self.max_attempts):
            return Status.FAILURE
        self.run.transitions += 1
        if where == "retry":
            self.decorated.stop(Status.INVALID)
            return Status.RUNNING  # the next tick runs the module again
        self.run.restart = True
        return Status.FAILURE


class _Restarts(py_trees.decorators.Decorator):
    """The chain's root: a failure that asked for a restart starts the sequence over."""

    def __init__(self, child, run: _Run, *, name: str):
        super().__init__(name=name, child=child)
        self.run = run

    def update(self):
        Status = py_trees.common.Status
        status = self.decorated.status
        if status == Status.FAILURE and self.run.restart:
            self.run.restart = False
            self.decorated.stop(Status.INVALID)
            return Status.RUNNING
        return status


def task_sequence(task: Task, behaviours: Mapping[str, Any], plan: Any, *, name: str | None = None,
                  max_attempts: int = 100):
    """A ``Sequence`` (with memory) over a sequential task's chain (:func:`vaplan.planners.vap.chain`):
    a :class:`PlanSwitch` per assignable node from ``behaviours[subtask] = (autonomous, manual)`` and
    ``behaviours[node_id]`` for fixed steps; failures follow the task's groups (module docstring).

    A ``failure_to`` another node than the start or the node itself has no sequence form and is a
    :class:`~vaplan.errors.PlanError`, as is a ``max_attempts`` that is neither -1 nor >= 1.
    """
    from vaplan._checks import check_int
    from vaplan.engine import chosen_groups
    from vaplan.planners.vap import chain

    max_attempts = check_int(max_attempts, "max_attempts", error=PlanError)
    if max_attempts != -1:
        check_int(max_attempts, "max_attempts other than -1 (unbounded)", low=1, error=PlanError)
    read_plan = plan_reader(plan)
    groups_of: dict[frozenset[str], dict] = {}
    run = _Run()

    def destination(nid: str, mode: str) -> Callable[[], str]:
        spec = task.nodes[nid].modes[mode]

        def where() -> str:
            auto = read_plan() & set(task.switchable)
            if auto not in groups_of:
                groups_of[auto] = chosen_groups(task, sorted(auto), every_mode=True)
            to = spec.groups[groups_of[auto].get((nid, mode), 0)].failure_to
            return "abort" if to is None else "retry" if to == nid else "restart"
        return where

    def wrap(nid: str, mode: str, child):
        tos = {g.failure_to for g in task.nodes[nid].modes[mode].groups if g.failure_to is not None} - {nid, task.start}
        if tos:
            raise PlanError(f"node {nid!r} ({mode}): a failure transition to {sorted(tos)[0]!r} has no "
                            "sequence form (only retries of the node and restarts from the start do): run "
                            "it with the Executive")
        if all(g.failure_to is None for g in task.nodes[nid].modes[mode].groups):
            return child
        return FailureTransition(child, destination(nid, mode), run, max_attempts, name=f"{nid} {mode}")

    children: list[Any] = []
    restarts = False
    for nid in chain(task):
        n = task.nodes[nid]
        if n.is_goal:
            continue
        restarts |= any(g.failure_to == task.start for spec in n.modes.values() for g in spec.groups)
        if n.kind == "fixed":
            if nid not in behaviours:
                raise PlanError(f"no behaviour for fixed step {nid!r}")
            children.append(wrap(nid, next(iter(n.modes)), behaviours[nid]))
            continue
        s = n.subtask  # an assignable node's, never None
        pair = behaviours.get(s) if s is not None else None
        if s is None or not isinstance(pair, Iterable) or len(tuple(pair)) != 2:
            reject(pair, f"behaviours[{s!r}]", "an (autonomous, manual) pair", error=PlanError)
        a, m = pair
        if len(n.modes) == 2:
            a, m = wrap(nid, "autonomous", a), wrap(nid, "manual", m)
        else:
            only = next(iter(n.modes))
            a, m = (wrap(nid, only, a), m) if only == "autonomous" else (a, wrap(nid, only, m))
        children.append(PlanSwitch(s, a, m, plan, name=f"{s}: {task.subtasks[s]}"))
    seq = py_trees.composites.Sequence(name=name or task.name, memory=True, children=children)
    return _Restarts(seq, run, name=f"restart {task.name}") if restarts else seq
