"""Expected-cost engine: E(start) of a plan (thesis Eq. 3.8, 3.9, 3.11, 3.13-3.15), on graphs with
or without loops, and the plan's success probability P(reach a goal).

With loops the plan is an absorbing Markov chain (a stochastic shortest-path problem where modes have
several groups); E is ``+inf`` at every node from which the task may never end (see
:mod:`vaplan.engine.reference` for the exact definitions).

The engine owns the cost kernels (the optimum's branch-and-bound search in
:mod:`vaplan.planners.optimum` is built on them): ``_compiled`` lays the task out as flat arrays
(:class:`CompiledTask`), ``_kernels`` holds the acyclic sweeps, the group and tie rules and the
ladder's scorers, ``_batch`` the analysis kernels, ``_ssp`` the loop solver, ``_cut`` the graph cut at
the start (restarts and retries in closed form) and ``_scorer`` the ladder's candidate scores on any
graph (the never-ending-loop checks are the model's, :mod:`vaplan.model._ending`, re-exported
here); the planners and the analysis package reach them through :mod:`vaplan.engine.kernels`,
everything else through the names below. ``_jit`` runs the kernels compiled by Numba on big tasks
and as plain Python on small ones, where Numba is not even imported (:func:`kernel_mode`).
:mod:`vaplan.engine.reference` is the plain evaluator they are tested against.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from vaplan._checks import clamp_probability
from vaplan.engine import _kernels as K
from vaplan.engine._compiled import CompiledTask, KernelArrays, compile_task
from vaplan.engine._jit import kernel_mode
from vaplan.errors import PlanError
from vaplan.model import (
    Task,
    Trap,
    never_ending_loops,
    refuse_never_ending_loops,
    trapped_plan,
    trapping_loops,
)

__all__ = ["CostResult", "expected_cost", "compile_task", "CompiledTask", "plan_vector", "evaluate_vector", "ties",
           "evaluate_plan", "evaluate_costs", "cheapest_group", "chosen_groups", "REL_TIE", "json_number",
           "never_ending_loops", "refuse_never_ending_loops", "trapped_plan", "trapping_loops", "Trap", "KernelArrays",
           "kernel_mode"]

REL_TIE = K.REL_TIE
#: The tie rule (:func:`vaplan.engine._kernels.ties`, the plain function: the kernels compile the same one).
ties = K.ties.py


def plan_vector(task: Task, autonomous: Iterable[str]) -> np.ndarray:
    """The plan as a 0/1 vector over ``task.switchable``.

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str
        The subtasks done autonomously; declared but non-switchable ones change nothing.

    Returns
    -------
    numpy.ndarray
        ``int8``, one entry per switchable subtask (1: autonomous).

    Raises
    ------
    vaplan.errors.PlanError
        For a subtask the task does not declare.

    Examples
    --------
    >>> from vaplan.engine import plan_vector
    >>> from vaplan.testing import toy_task
    >>> plan_vector(toy_task(), ["grasp"]).tolist()
    [0, 1]
    """
    autonomous = list(autonomous)
    unknown = [s for s in autonomous if s not in task.subtasks]
    if unknown:
        raise PlanError(f"unknown subtask {unknown[0]!r} (declared: {', '.join(task.subtasks)})")
    return compile_task(task).plan_vector(autonomous)


def evaluate_vector(task: Task, plan: np.ndarray) -> np.ndarray:
    """E at every node (evaluation order) for a 0/1 plan vector over ``task.switchable`` (Eq. 3.8).

    Parameters
    ----------
    task : Task
        The task.
    plan : numpy.ndarray
        A 0/1 vector over ``task.switchable`` (see :func:`plan_vector`).

    Returns
    -------
    numpy.ndarray
        The expected cost until the task ends at every node, in the compiled evaluation order
        (``inf`` where it may never end).
    """
    return evaluate_costs(compile_task(task), plan)


def evaluate_costs(ct: CompiledTask, plan: np.ndarray) -> np.ndarray:
    """E at every node (evaluation order) for a 0/1 plan vector, without P (Eq. 3.8).

    What :func:`evaluate_plan` computes first, for callers that need no success probabilities
    (candidate scores, bounds): one sweep on a graph without loops, one chain solve with loops.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task (:func:`compile_task`).
    plan : numpy.ndarray
        A 0/1 vector over the switchable subtasks.

    Returns
    -------
    numpy.ndarray
        The expected cost until the task ends (``inf`` where it may never end).
    """
    plan = np.ascontiguousarray(plan, dtype=np.int8)
    if ct.cyclic:
        from vaplan.engine import _ssp

        return _ssp.evaluate(ct, plan, success=False)[0]
    E = np.empty(ct.n_nodes)
    K.evaluate(ct.arrays, plan, E)
    return E


def evaluate_plan(ct: CompiledTask, plan: np.ndarray, *, task: Task | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(E, P)`` at every node (evaluation order) for a 0/1 plan vector (Eq. 3.8).

    Parameters
    ----------
    ct : CompiledTask
        The compiled task (:func:`compile_task`).
    plan : numpy.ndarray
        A 0/1 vector over the switchable subtasks.
    task : Task or None, default None
        Not needed (kept for callers that pass it).

    Returns
    -------
    E : numpy.ndarray
        The expected cost until the task ends (``inf`` where it may never end).
    P : numpy.ndarray
        The probability of reaching a goal.
    """
    plan = np.ascontiguousarray(plan, dtype=np.int8)
    if ct.cyclic:
        from vaplan.engine import _ssp

        E, P = _ssp.evaluate(ct, plan)
        assert P is not None
        return E, P
    E = np.empty(ct.n_nodes)
    P = np.empty(ct.n_nodes)
    K.evaluate_success(ct.arrays, plan, E, P)
    return E, P


def cheapest_group(values) -> int:
    """The group a mode with several groups follows (Models I/II, Sec. 3.3).

    The first, in declaration order, whose value ties the minimum (:func:`ties`, relative
    ``1e-9``). Every part of vaplan that picks a group uses this rule.

    Parameters
    ----------
    values : sequence of float
        The groups' values ``sum_o p_o (c_o + E(o.to)) + f (c_f + E(failure_to))`` (``inf`` for a
        group that may never end).

    Returns
    -------
    int
        The chosen group's index.

    Examples
    --------
    >>> from vaplan.engine import cheapest_group
    >>> cheapest_group([3.0, 2.0, 2.0 + 1e-12])
    1
    """
    vals = [float(v) for v in values]
    best = min(vals)
    return next(i for i, v in enumerate(vals) if v == best or ties(v, best))


def chosen_groups(task: Task, autonomous: Iterable[str] = (), *, every_mode: bool = False) -> dict[tuple[str, str], int]:
    """``(node, mode) -> group index`` each mode follows under the plan.

    The group is :func:`cheapest_group` of its groups' values under the plan's E (Models I/II,
    Sec. 3.3). Modes the plan does not use are rated with the plan's E all the same (what a switch
    at run time would follow).

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str, default ()
        The plan's autonomous subtasks.
    every_mode : bool, default False
        List every mode of every node (single-group modes map to 0); by default only modes with
        several groups are listed.

    Returns
    -------
    dict of (str, str) to int
        The chosen group index per ``(node id, mode name)``.
    """
    res = expected_cost(task, autonomous)
    E = res.nodes
    out: dict[tuple[str, str], int] = {}
    for nid, node in task.nodes.items():
        for mname, m in node.modes.items():
            if len(m.groups) == 1:
                if every_mode:
                    out[(nid, mname)] = 0
                continue
            out[(nid, mname)] = cheapest_group(_group_value(g, E) for g in m.groups)
    return out


def _group_value(g, E: Mapping[str, float]) -> float:
    fail = g.failure_probability
    after = E[g.failure_to] if (g.failure_to is not None and fail > 0.0) else 0.0
    return sum(o.p * (o.cost + E[o.to]) for o in g.outcomes) + fail * (g.failure_cost + after)


def json_number(x: float) -> float | None:
    """A value for JSON: ``+inf`` (never finishes) is ``null``.

    Parameters
    ----------
    x : float
        A cost.

    Returns
    -------
    float or None
        ``x``, or None when it is infinite.
    """
    return None if x == np.inf else float(x)


@dataclass(frozen=True)
class CostResult:
    """The expected cost of one plan.

    Attributes
    ----------
    autonomous : tuple of str
        The switchable subtasks the plan runs autonomously (declaration order).
    expected_cost : float
        E(start): the expected cost until the task ends (a goal or an abort); ``inf`` when the plan
        may never finish (a loop it does not leave with probability 1).
    values : ndarray
        E at every node, in evaluation order (see :attr:`nodes` for ids).
    success_probability : float
        P(reach a goal) from the start under the plan.
    semantics : {"finish", "thesis"}
        The reading of the task file that produced it (:mod:`vaplan.engine.thesis`).
    modes : Mapping of str to str
        The plan as subtask -> mode, over the subtasks with a choice (:func:`vaplan.model.choices`).
    """

    autonomous: tuple[str, ...]
    expected_cost: float
    values: np.ndarray = field(repr=False)
    _ids: tuple[str, ...] = field(repr=False, default=())
    _order: tuple[str, ...] = field(repr=False, default=())
    success_probability: float = 1.0
    success_values: np.ndarray | None = field(repr=False, default=None)
    semantics: str = "finish"
    modes: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))
        if self.success_values is not None:  # P at every node, clipped as the scalar is
            object.__setattr__(self, "success_values", np.clip(self.success_values, 0.0, 1.0))

    @property
    def finishes(self) -> bool:
        """Whether the plan ends with probability 1 (``expected_cost`` is finite)."""
        return bool(np.isfinite(self.expected_cost))

    @property
    def nodes(self) -> Mapping[str, float]:
        """Node id -> E(node), in the task's node declaration order."""
        pos = {nid: i for i, nid in enumerate(self._ids)}
        return {nid: float(self.values[pos[nid]]) for nid in self._order}

    @property
    def node_success(self) -> Mapping[str, float]:
        """Node id -> P(reach a goal from the node), in the task's node declaration order."""
        pos = {nid: i for i, nid in enumerate(self._ids)}
        vals = self.success_values
        return {nid: float(vals[pos[nid]]) for nid in self._order} if vals is not None else {}

    def to_dict(self) -> dict:
        """The JSON of ``vaplan cost --json``; an infinite E (never finishes) is ``null``."""
        return {"expected_cost": json_number(self.expected_cost),
                "success_probability": float(self.success_probability),
                "nodes": {k: json_number(v) for k, v in self.nodes.items()},
                "semantics": self.semantics,
                "autonomous": list(self.autonomous),
                "modes": dict(self.modes)}


def expected_cost(task: Task, autonomous: Iterable[str] = (), *, semantics: str = "finish",
                  modes: Mapping[str, str] | None = None) -> CostResult:
    """Expected cost of the plan that runs ``autonomous`` subtasks autonomously, the rest manually
    (or of the modes plan ``modes``).

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str, default ()
        Subtask ids to run autonomously. Other switchable subtasks run manually; naming a
        non-switchable subtask changes nothing; an undeclared subtask is a :class:`PlanError`. A
        mapping here is a modes plan (as ``modes``).
    semantics : {"finish", "thesis"}, default "finish"
        The reading of the file: ``finish``, a failure with ``failure_to`` continues there (E is the
        expected cost to finish); ``thesis``, every failure ends the task at a constant cost
        (Eq. 3.11-3.15 as printed; :mod:`vaplan.engine.thesis`).
    modes : mapping of str to str, optional
        A modes plan (subtask -> one of the task's :attr:`~vaplan.model.Task.modes`) in place of
        ``autonomous``: each node runs the plan's mode of its subtask, or the offered mode nearest in
        degree (:func:`vaplan.model.resolve`); a subtask the plan does not name runs its lowest-degree
        mode. ``autonomous`` means the listed subtasks at the highest-degree mode (declared first),
        the others at the lowest.

    Returns
    -------
    CostResult
        E(start) of the plan (Eq. 3.8; ``inf`` when it may never finish), E at every node and the
        probability of reaching a goal.

    Examples
    --------
    >>> import vaplan
    >>> t = vaplan.loads_task('''
    ... name: one step
    ... start: a
    ... subtasks: {P1: pick}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {cost: 2, next: [{to: g, p: 0.5}], failure_cost: 10},
    ...       manual: {cost: 6, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> vaplan.expected_cost(t, autonomous=["P1"]).expected_cost
    7.0
    """
    names = tuple(task.nodes)  # a reading may add nodes of its own: the result shows the file's
    from vaplan.model import check_modes_plan, fixed_view, modes_of_autonomous, plan_autonomous

    if modes is None and isinstance(autonomous, Mapping):  # a modes plan given in autonomous's place
        modes, autonomous = autonomous, ()
    if modes is not None:
        if list(autonomous):
            raise PlanError("give autonomous or modes, not both")
        plan = check_modes_plan(task, modes)
        res = expected_cost(fixed_view(task, plan), semantics=semantics)
        return dataclasses.replace(res, autonomous=plan_autonomous(task, plan), modes=plan)
    autonomous = list(autonomous)
    if semantics != "finish":
        from vaplan.engine.thesis import reading

        task = reading(task, semantics)
    ct = compile_task(task)
    vec = plan_vector(task, autonomous)
    E, P = evaluate_plan(ct, vec, task=task)
    auto = tuple(s for s, on in zip(ct.switchable, vec, strict=True) if on)
    return CostResult(auto, float(E[ct.start]), E, ct.ids, names, float(P[ct.start]), P,
                      semantics=semantics, modes=modes_of_autonomous(task, auto))
