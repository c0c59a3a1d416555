"""The exact global optimum over all 2^K plans (the thesis' Ch. 7 asks for it).

Methods (a registry, as ``scipy.optimize``):

- ``bellman``: when no subtask labels more than one switchable node, the optimum decomposes node by
  node: ``E*(n) = min(E_auto(n), E_man(n))`` in one pass (linear time).
- ``branch_and_bound``: subtasks that label several switchable nodes are branched on; the bound is the
  independent-per-node relaxation (every undecided node takes its own best mode), a lower bound because
  it optimises over a superset of the consistent plans. A relaxation whose choices agree, subtask by
  subtask, on every node the relaxed policy can reach is feasible and closes its subtree.
- ``exhaustive``: evaluates every plan (the reference; refuses K > 30).
- ``auto``: ``bellman`` when it applies, else ``branch_and_bound``.

On a graph with loops the same methods run on the loop solver (:mod:`vaplan.engine.kernels`):
``bellman`` solves the per-node relaxation exactly as one stochastic shortest-path problem whose
actions are (mode, group) pairs (policy iteration over proper policies: with unique subtasks its
choices form a plan, so it is the optimum); ``branch_and_bound`` uses that relaxation as its bound,
which stays a lower bound on loops (an optimum over a superset of the plans); ``exhaustive``
evaluates every plan. A plan that may never finish costs ``inf``; when every plan does, the
all-manual plan is returned with ``inf``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from vaplan._checks import clamp_probability
from vaplan.engine import (
    CompiledTask,
    compile_task,
    evaluate_costs,
    evaluate_plan,
    json_number,
    ties,
)
from vaplan.engine import kernels as K
from vaplan.engine.kernels import array_work, kernel
from vaplan.engine.thesis import FINISH, check_semantics, reading
from vaplan.errors import PlanError
from vaplan.model import Task

__all__ = ["OptimumResult", "optimum", "METHODS", "repeated_subtasks"]

EXHAUSTIVE_MAX_K = 30


@dataclass(frozen=True)
class OptimumResult:
    """A globally optimal plan. ``to_dict()`` is the JSON of ``vaplan optimum --json``.

    Attributes
    ----------
    autonomous : tuple of str
        The subtasks the optimal plan does autonomously.
    expected_cost : float
        Its E(start) (``inf``: no plan finishes).
    method : str
        The method that ran (after ``auto`` resolved).
    nodes_explored : int
        Search nodes visited (1 for closed-form methods).
    success_probability : float
        The probability of reaching a goal under the plan.
    semantics : {"finish", "thesis"}
        The reading of the task file that produced it (:mod:`vaplan.engine.thesis`).
    modes : Mapping of str to str
        The plan as subtask -> mode (every subtask with a choice).
    """

    autonomous: tuple[str, ...]
    expected_cost: float  # inf when even the best plan may never finish
    method: str
    nodes_explored: int = 1
    success_probability: float = 1.0  # P(reach a goal) under the plan
    semantics: str = "finish"
    modes: Mapping[str, str] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    def to_dict(self) -> dict:
        """The JSON of ``vaplan optimum --json``.

        Returns
        -------
        dict
            Keys ``autonomous``, ``expected_cost`` (``null`` when infinite), ``success_probability``,
            ``method``, ``semantics`` and ``modes`` (subtask -> mode).
        """
        return {"autonomous": list(self.autonomous), "expected_cost": json_number(self.expected_cost),
                "success_probability": self.success_probability, "method": self.method,
                "semantics": self.semantics, "modes": dict(self.modes)}


def repeated_subtasks(ct: CompiledTask) -> list[int]:
    """Indices of switchable subtasks labelling more than one switchable node.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.

    Returns
    -------
    list of int
        Indices into the switchable subtasks, ascending.
    """
    counts = np.bincount(ct.switch[ct.switch >= 0], minlength=len(ct.switchable))
    return [int(s) for s in np.flatnonzero(counts > 1)]


def _result(ct: CompiledTask, plan: np.ndarray, method: str, explored: int = 1) -> OptimumResult:
    plan = np.ascontiguousarray(plan, np.int8)
    E, P = evaluate_plan(ct, plan)
    auto = tuple(s for s, on in zip(ct.switchable, plan, strict=True) if on)
    return OptimumResult(auto, float(E[ct.start]), method, explored, float(P[ct.start]))


def _plan_from_choice(ct: CompiledTask, choice: np.ndarray, base: np.ndarray) -> np.ndarray:
    """A plan vector taking each switchable subtask's choice from its (first reachable) node."""
    plan = base.copy()
    reach = np.zeros(ct.n_nodes, np.int8)
    K.reachable(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, choice, ct.start, reach)
    for i in np.flatnonzero((ct.switch >= 0) & (reach == 1)):
        plan[ct.switch[i]] = choice[i]
    return plan


def _bellman(ct: CompiledTask) -> OptimumResult:
    if repeated_subtasks(ct):
        raise PlanError("method 'bellman' needs every subtask to label at most one switchable node; use 'branch_and_bound'")
    if ct.cyclic:
        _, choice, _ = K.loop_relaxed(ct, np.full(len(ct.switchable), -1, np.int8))
        plan = np.zeros(len(ct.switchable), np.int8)
        sw = np.flatnonzero(ct.switch >= 0)
        plan[ct.switch[sw]] = choice[sw]
        return _result(ct, plan, "bellman")
    E = np.empty(ct.n_nodes)
    choice = np.empty(ct.n_nodes, np.int8)
    undecided = np.full(len(ct.switchable), -1, np.int8)
    K.relaxed(ct.arrays, undecided, E, choice)
    plan = np.zeros(len(ct.switchable), np.int8)
    for i in np.flatnonzero(ct.switch >= 0):
        plan[ct.switch[i]] = choice[i]
    return _result(ct, plan, "bellman")


def _exhaustive(ct: CompiledTask) -> OptimumResult:
    k = len(ct.switchable)
    if k > EXHAUSTIVE_MAX_K:
        raise PlanError(f"method 'exhaustive' would evaluate 2^{k} plans; it is limited to K <= {EXHAUSTIVE_MAX_K}")
    if ct.cyclic:
        best, best_mask = np.inf, 0
        for mask in range(1 << k):
            plan = np.array([(mask >> i) & 1 for i in range(k)], np.int8)
            v = float(evaluate_costs(ct, plan)[ct.start])
            if mask == 0 or (v < best and not ties(v, best)):
                best, best_mask = v, mask
        plan = np.array([(best_mask >> i) & 1 for i in range(k)], np.int8)
        return _result(ct, plan, "exhaustive", 1 << k)
    E = np.empty(ct.n_nodes)
    _, mask = K.exhaustive(ct.arrays, k, ct.start, E)
    plan = np.array([(mask >> i) & 1 for i in range(k)], np.int8)
    return _result(ct, plan, "exhaustive", 1 << k)


@kernel(work=lambda args: array_work(args[:1]) * max(1, args[1]) ** 2)
def _bb_kernel(t, k, start, sw_nodes, best_plan, best_val):
    """Depth-first branch and bound over the repeated subtasks (see :func:`_branch_and_bound`).

    ``best_plan``/``best_val`` hold the incumbent (``inf`` for none) and receive the optimum.
    Returns ``(best_val, explored)``.
    """
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    n = mode_auto.shape[0]
    E = np.empty(n)
    choice = np.empty(n, np.int8)
    reach = np.zeros(n, np.int8)
    ones = np.zeros(k, np.int64)
    total = np.zeros(k, np.int64)
    # a DFS stack: each popped node pushes at most two children, so depth * 1 + 2 entries suffice
    stack = np.empty((2 * k + 2, k), np.int8)
    stack[0, :] = -1
    top = 1
    explored = 0
    while top > 0:
        top -= 1
        d = stack[top].copy()
        explored += 1
        K.relaxed(t, d, E, choice)
        val = E[start]
        if val > best_val or (best_val < np.inf and abs(val - best_val) <= 1e-9 * max(abs(val), abs(best_val))):
            continue
        K.reachable(mode_auto, mode_man, switch, mode_g0, group_o0, out_to, choice, start, reach)
        ones[:] = 0
        total[:] = 0
        for j in range(sw_nodes.shape[0]):
            i = sw_nodes[j]
            s = switch[i]
            if reach[i] == 1 and d[s] < 0:
                total[s] += 1
                ones[s] += choice[i]
        # branch on the conflicting subtask with the most live nodes (first on ties)
        bs = -1
        for s in range(k):
            if total[s] > 0 and 0 < ones[s] < total[s] and (bs < 0 or total[s] > total[bs]):
                bs = s
        if bs < 0:  # feasible: the relaxed choices agree per subtask on every reachable node
            best_val = val
            for s in range(k):
                best_plan[s] = d[s] if d[s] >= 0 else 0
            for j in range(sw_nodes.shape[0]):
                i = sw_nodes[j]
                if reach[i] == 1:
                    best_plan[switch[i]] = choice[i]
            continue
        first = 1 if ones[bs] * 2 >= total[bs] else 0
        for v in (1 - first, first):  # pushed last is explored first
            stack[top, :] = d
            stack[top, bs] = v
            top += 1
    return best_val, explored


@kernel(work=lambda args: array_work(args[:1]) * (4 * args[2].shape[0] + 4) * args[2].shape[0])
def _local_search(t, start, plan):
    """Improve ``plan`` in place by single flips (best improvement beyond the tie rule); returns its cost."""
    n = t.mode_auto.shape[0]
    k = plan.shape[0]
    E = np.empty(n)
    K.evaluate(t, plan, E)
    cur = E[start]
    for _ in range(4 * k + 4):
        best_s = -1
        best = cur
        for s in range(k):
            plan[s] = 1 - plan[s]
            K.evaluate(t, plan, E)
            v = E[start]
            plan[s] = 1 - plan[s]
            if v < best and not abs(v - best) <= 1e-9 * max(abs(v), abs(best)):
                best, best_s = v, s
        if best_s < 0:
            break
        plan[best_s] = 1 - plan[best_s]
        cur = best
    return cur


def _incumbent_vector(ct: CompiledTask, incumbent) -> np.ndarray:
    """A plan vector from an incumbent given as a 0/1 vector over ``ct.switchable`` or subtask ids."""
    k = len(ct.switchable)
    if isinstance(incumbent, np.ndarray) and incumbent.dtype.kind in "biu":
        if incumbent.shape != (k,):
            raise PlanError(f"incumbent plan vector has shape {incumbent.shape}; expected ({k},)")
        return np.ascontiguousarray(incumbent != 0, np.int8)
    names = [incumbent] if isinstance(incumbent, str) else list(incumbent)
    unknown = [s for s in names if s not in ct.switchable]
    if unknown:
        raise PlanError(f"incumbent: {unknown[0]!r} is not a switchable subtask")
    return ct.plan_vector(names)


def _branch_and_bound(ct: CompiledTask, *, incumbent=None) -> OptimumResult:
    """Depth-first branch and bound (compiled), warm-started by an incumbent.

    The incumbent is ``incumbent`` (a plan vector or autonomous subtask ids, e.g. the previous optimum
    re-evaluated under new parameters) or, without one, the root relaxation's choices (majority vote
    per subtask over the nodes the relaxed policy reaches); either is first improved by single-subtask
    flips. Subtrees whose relaxation bound is not below the incumbent beyond the tie rule are pruned,
    so a good incumbent prunes most of the tree. Any plan tying the optimum may be returned.
    """
    if ct.cyclic:
        return _branch_and_bound_loops(ct, incumbent=incumbent)
    k = len(ct.switchable)
    args = ct.arrays
    sw_nodes = np.flatnonzero(ct.switch >= 0).astype(np.int64)
    if incumbent is not None:
        plan = _incumbent_vector(ct, incumbent).copy()
    else:
        E = np.empty(ct.n_nodes)
        choice = np.empty(ct.n_nodes, np.int8)
        reach = np.zeros(ct.n_nodes, np.int8)
        K.relaxed(args, np.full(k, -1, np.int8), E, choice)
        K.reachable(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, choice, ct.start, reach)
        live = sw_nodes[reach[sw_nodes] == 1]
        ones = np.bincount(ct.switch[live], weights=choice[live], minlength=k)
        total = np.bincount(ct.switch[live], minlength=k)
        plan = (ones * 2 > total).astype(np.int8)
    plan = np.ascontiguousarray(plan, np.int8)
    best_val = _local_search(args, ct.start, plan) if k else np.inf
    _, explored = _bb_kernel(args, k, ct.start, sw_nodes, plan, float(best_val))
    return _result(ct, plan, "branch_and_bound", int(explored))


def _branch_and_bound_loops(ct: CompiledTask, *, incumbent=None) -> OptimumResult:
    """Branch and bound on a graph with loops: the bound is :func:`vaplan.engine.kernels.loop_relaxed`
    (exact per-node relaxation, a lower bound over the consistent plans, loops included); a
    relaxation whose choices agree per subtask on every node its policy reaches is feasible (its plan
    then costs exactly the bound) and closes its subtree. Depth first, incumbent-pruned."""
    k = len(ct.switchable)
    sw_nodes = np.flatnonzero(ct.switch >= 0)
    if incumbent is not None:
        best_plan = _incumbent_vector(ct, incumbent).copy()
    else:
        best_plan = np.zeros(k, np.int8)
    best_val = float(evaluate_costs(ct, best_plan)[ct.start])
    stack = [np.full(k, -1, np.int8)]
    explored = 0
    while stack:
        d = stack.pop()
        explored += 1
        E, choice, reach = K.loop_relaxed(ct, d)
        val = float(E[ct.start])
        if val == np.inf or val > best_val or ties(val, best_val):
            continue
        live = sw_nodes[(reach[sw_nodes] == 1) & (d[ct.switch[sw_nodes]] < 0)]
        subs = ct.switch[live]
        ones = np.bincount(subs, weights=choice[live], minlength=k)
        total = np.bincount(subs, minlength=k)
        conflict = (ones > 0) & (ones < total)
        if not conflict.any():
            plan = np.where(d >= 0, d, 0).astype(np.int8)
            plan[subs] = choice[live]
            best_plan, best_val = plan, val
            continue
        bs = int(np.argmax(np.where(conflict, total, -1)))
        first = 1 if ones[bs] * 2 >= total[bs] else 0
        for v in (1 - first, first):  # pushed last is explored first
            child = d.copy()
            child[bs] = v
            stack.append(child)
    return _result(ct, best_plan, "branch_and_bound", explored)


METHODS: dict[str, Callable[[CompiledTask], OptimumResult]] = {
    "bellman": _bellman,
    "branch_and_bound": _branch_and_bound,
    "exhaustive": _exhaustive,
}


def optimum(task: Task | CompiledTask, method: str = "auto", *, incumbent=None,
            semantics: str = "finish") -> OptimumResult:
    """The globally optimal plan over all 2^K assignments of the switchable subtasks.

    Parameters
    ----------
    task : Task or CompiledTask
        The task, or its compiled arrays (for callers that patch arrays of their own, such as
        :class:`vaplan.analysis.OnlinePlanner`).
    method : {"auto", "bellman", "branch_and_bound", "exhaustive"}
        ``auto`` picks ``bellman`` when no subtask labels several switchable nodes, else
        ``branch_and_bound``. The result's ``method`` says which ran.
    incumbent : sequence of str or ndarray, optional
        A known plan (autonomous subtask ids, or a 0/1 vector over ``task.switchable``) that warm-starts
        ``branch_and_bound`` (e.g. the previous optimum after a parameter change): its cost is the
        initial upper bound, so a good incumbent prunes most of the search. The result is optimal
        either way; among tying plans any may be returned. Ignored by the other methods.
    semantics : {"finish", "thesis"}, default "finish"
        The reading of the file (see :func:`vaplan.expected_cost`; :mod:`vaplan.engine.thesis`).
        A compiled task is evaluated as compiled: ``thesis`` needs a :class:`Task`.

    Returns
    -------
    OptimumResult
        The optimal plan, its expected cost and the method that ran.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> best = vaplan.optimum(task)
    >>> best.expected_cost <= min(lv.expected_cost for lv in vaplan.levels(task).levels) + 1e-9
    True
    """
    if isinstance(task, Task) and task.multimode:
        from vaplan.planners.modes import mode_optimum

        if check_semantics(semantics) != FINISH:
            return dataclasses.replace(optimum(reading(task, semantics), method), semantics=semantics)
        got = mode_optimum(task, method)
        return OptimumResult(got["autonomous"], got["expected_cost"], got["method"], got["nodes_explored"],
                             got["success_probability"], modes=got["modes"])
    if check_semantics(semantics) != FINISH:
        if isinstance(task, CompiledTask):
            raise PlanError("semantics 'thesis' reads a task file: pass the Task, not its compiled arrays")
        best = optimum(reading(task, semantics), method, incumbent=incumbent)
        return dataclasses.replace(best, semantics=semantics)
    ct = task if isinstance(task, CompiledTask) else compile_task(task)
    if method == "auto":
        method = "branch_and_bound" if repeated_subtasks(ct) else "bellman"
    try:
        fn = METHODS[method]
    except KeyError:
        raise PlanError(f"unknown optimum method {method!r}; choose from 'auto', {', '.join(map(repr, METHODS))}") from None
    if incumbent is not None and method == "branch_and_bound":
        res = _branch_and_bound(ct, incumbent=incumbent)
    else:
        res = fn(ct)
    from vaplan.model import AUTONOMOUS, MANUAL

    return dataclasses.replace(res, modes={s: AUTONOMOUS if s in res.autonomous else MANUAL for s in ct.switchable})
