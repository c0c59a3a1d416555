"""Modes beyond ``autonomous`` and ``manual``: graded autonomy and several modules per subtask.

A task's :attr:`~vaplan.model.Task.modes` map each mode name to an autonomy degree in [0, 1], in
declaration order (the tie order); an assignable node offers any non-empty subset of them. A **modes
plan** maps each subtask to one mode; a node whose subtask's mode it does not offer runs the offered
mode nearest in degree, ties going to the mode declared first (:func:`resolve`).

A subtask's **choices** are the modes offered by its nodes that offer at least two (on a file with
only ``autonomous`` and ``manual``: both, for the switchable subtasks); a subtask without choices
runs what its nodes offer whatever the plan says.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import replace
from types import MappingProxyType

from vaplan.errors import PlanError
from vaplan.model._task import AUTONOMOUS, FIXED, MANUAL, Node, Task

__all__ = ["resolve", "choices", "lowest_mode", "top_mode", "node_modes", "two_mode_view", "fixed_view",
           "modes_of_autonomous", "check_modes_plan", "plan_autonomous", "reduce_as_document"]


def lowest_mode(task: Task) -> str:
    """The first declared mode of the lowest degree (the level-0 mode of every subtask).

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    str
        The mode's name.
    """
    low = min(task.modes.values())
    return next(m for m, d in task.modes.items() if d == low)


def top_mode(task: Task) -> str:
    """The first declared mode of the highest degree (what ``--autonomous`` runs).

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    str
        The mode's name.
    """
    high = max(task.modes.values())
    return next(m for m, d in task.modes.items() if d == high)


def resolve(task: Task, node: Node, mode: str) -> str:
    """The mode ``node`` runs when its subtask's plan mode is ``mode``.

    ``mode`` itself when the node offers it, else the offered mode nearest in degree (ties: the
    mode declared first in :attr:`Task.modes`). Fixed steps run ``fixed``.

    Parameters
    ----------
    task : Task
        The task (its modes' degrees).
    node : Node
        An assignable node or a fixed step.
    mode : str
        The plan's mode for the node's subtask.

    Returns
    -------
    str
        The name of the mode the node runs.

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.model import resolve
    >>> t = vaplan.loads_task('''
    ... name: graded
    ... modes: {manual: 0, assisted: 0.5, autonomous: 1}
    ... start: a
    ... subtasks: {P1: pick}
    ... nodes:
    ...   a: {subtask: P1, manual: {cost: 6, next: [{to: g, p: 1}]}, autonomous: {cost: 2, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> resolve(t, t.nodes["a"], "assisted")
    'manual'
    """
    if node.kind == FIXED:
        return FIXED
    if mode in node.modes:
        return mode
    want = task.modes[mode]
    order = {m: i for i, m in enumerate(task.modes)}
    return min(node.modes, key=lambda m: (abs(task.modes[m] - want), order[m]))


def choices(task: Task) -> Mapping[str, tuple[str, ...]]:
    """Subtask -> the modes a plan can choose between, in declaration order (module docstring);
    subtasks without a choice are left out. Declaration order of the subtasks.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    Mapping of str to tuple of str
        Subtask -> its choices.

    Examples
    --------
    >>> from vaplan.testing import toy_task
    >>> dict(choices(toy_task()))
    {'locate': ('manual', 'autonomous'), 'grasp': ('manual', 'autonomous')}
    """

    def compute():
        offered: dict[str, set[str]] = {}
        for n in task.nodes.values():
            if n.kind == "assignable" and len(n.modes) > 1:
                offered.setdefault(n.subtask or "", set()).update(n.modes)
        return MappingProxyType({s: tuple(m for m in task.modes if m in offered[s])
                                 for s in task.subtasks if s in offered})

    return task.cached("mode_choices", compute)


def check_modes_plan(task: Task, plan: Mapping[str, str], *, where: str = "plan") -> dict[str, str]:
    """``plan`` completed: every subtask with choices mapped to a mode (the lowest-degree one when
    the plan does not name it); undeclared subtasks or modes are a :class:`PlanError` naming the
    nearest.

    Parameters
    ----------
    task : Task
        The task.
    plan : mapping of str to str
        Subtask -> mode.
    where : str, default "plan"
        What error messages name.

    Returns
    -------
    dict of str to str
        The plan over every subtask with choices.
    """
    from vaplan._checks import did_you_mean

    for s, m in plan.items():
        if s not in task.subtasks:
            raise PlanError(f"{where}: unknown subtask {s!r}{did_you_mean(str(s), task.subtasks)}")
        if m not in task.modes:
            raise PlanError(f"{where}: {s}={m}: undeclared mode{did_you_mean(str(m), task.modes)} "
                            f"(modes: {', '.join(task.modes)})")
    low = lowest_mode(task)
    return {s: plan.get(s, low) for s in choices(task)}


def modes_of_autonomous(task: Task, autonomous: Iterable[str]) -> dict[str, str]:
    """The modes plan ``--autonomous`` means: the listed subtasks at :func:`top_mode`, the others at
    :func:`lowest_mode` (every subtask with choices).

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str
        The subtasks run autonomously.

    Returns
    -------
    dict of str to str
        The modes plan.
    """
    auto = set(autonomous)
    hi, lo = top_mode(task), lowest_mode(task)
    return {s: (hi if s in auto else lo) for s in choices(task)}


def plan_autonomous(task: Task, plan: Mapping[str, str]) -> tuple[str, ...]:
    """The subtasks a modes plan runs at degree 1, in declaration order (the results' ``autonomous``).

    Parameters
    ----------
    task : Task
        The task.
    plan : mapping of str to str
        A modes plan.

    Returns
    -------
    tuple of str
        The subtasks at degree 1.
    """
    return tuple(s for s in task.subtasks if s in plan and task.modes[plan[s]] == 1.0)


def node_modes(task: Task, plan: Mapping[str, str]) -> dict[str, str]:
    """Node id -> the mode it runs under the modes ``plan`` (goals left out; a subtask the plan does
    not name at :func:`lowest_mode`).

    Parameters
    ----------
    task : Task
        The task.
    plan : mapping of str to str
        A modes plan.

    Returns
    -------
    dict of str to str
        Node id -> mode name.
    """
    low = lowest_mode(task)
    out: dict[str, str] = {}
    for nid, n in task.nodes.items():
        if n.is_goal:
            continue
        out[nid] = resolve(task, n, plan.get(n.subtask or "", low)) if n.kind != FIXED else FIXED
    return out


def fixed_view(task: Task, plan: Mapping[str, str], *, keep_names: bool = False) -> Task:
    """A two-mode task in which every assignable node offers only the mode it runs under ``plan``
    (as ``manual``): its all-manual plan is ``plan`` (what evaluates a modes plan on the engine).
    With ``keep_names``, each node's one mode keeps its name and the task its modes (what the
    exports and drawings of a modes plan show: every node runs its only mode).

    Parameters
    ----------
    task : Task
        The task.
    plan : mapping of str to str
        A modes plan.
    keep_names : bool, default False
        Keep the modes' names (see above).

    Returns
    -------
    Task
        The task that runs only ``plan``.
    """
    chosen = node_modes(task, plan)
    nodes = {}
    for nid, n in task.nodes.items():
        if n.kind == "assignable":
            n = replace(n, modes=MappingProxyType({chosen[nid] if keep_names else MANUAL: n.modes[chosen[nid]]}))
        nodes[nid] = n
    if keep_names:
        return replace(task, nodes=MappingProxyType(nodes), contexts=MappingProxyType({}))
    return replace(task, nodes=MappingProxyType(nodes), modes=_default(), contexts=MappingProxyType({}))


def two_mode_view(task: Task) -> Task:
    """The task as ``--autonomous`` plans it (:attr:`Task.two_mode`): each assignable node's
    ``manual`` is the mode it runs at :func:`lowest_mode`, its ``autonomous`` the mode at
    :func:`top_mode` (a node where both are the same offers that one alone, under ``autonomous``
    when its degree is the highest, else ``manual``).

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    Task
        A task with the modes ``autonomous`` and ``manual`` only.
    """
    lo, hi = lowest_mode(task), top_mode(task)
    top = task.modes[hi]
    nodes = {}
    for nid, n in task.nodes.items():
        if n.kind == "assignable":
            a, b = resolve(task, n, lo), resolve(task, n, hi)
            if a != b:
                modes = {AUTONOMOUS: n.modes[b], MANUAL: n.modes[a]}
            else:
                modes = {AUTONOMOUS if task.modes[a] == top else MANUAL: n.modes[a]}
            n = replace(n, modes=MappingProxyType(modes))
        nodes[nid] = n
    return replace(task, nodes=MappingProxyType(nodes), modes=_default(), contexts=MappingProxyType({}))


def _default():
    from vaplan.model._task import DEFAULT_MODES

    return DEFAULT_MODES


def refuse_several_modes(task: Task, what: str) -> None:
    """Raise :class:`PlanError` when ``task`` has modes of its own and ``what`` plans over two only."""
    if task.multimode:
        raise PlanError(f"{what} handles tasks with the modes autonomous and manual only; {task.name!r} declares "
                        f"{', '.join(task.modes)}")


def reduce_as_document(task: Task) -> tuple:
    """``Task.__reduce__`` for a task with modes or contexts of its own: its document, read back."""
    from vaplan.model._write import task_to_dict

    return _from_document, (task_to_dict(task), task.source)


def _from_document(doc: dict, source: str | None) -> Task:
    from vaplan.model._validate import validate

    return validate(doc, source=source, warn=False)
