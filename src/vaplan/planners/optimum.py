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
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vaplan.engine import _kernels as K
from vaplan.engine import compile_task, kernel_args, ties
from vaplan.engine._compiled import CompiledTask
from vaplan.errors import PlanError
from vaplan.model import Task

__all__ = ["OptimumResult", "optimum", "METHODS", "repeated_subtasks"]

EXHAUSTIVE_MAX_K = 30


@dataclass(frozen=True)
class OptimumResult:
    """A globally optimal plan. ``to_dict()`` is the JSON of ``vaplan optimum --json``."""

    autonomous: tuple[str, ...]
    expected_cost: float
    method: str
    nodes_explored: int = 1

    def to_dict(self) -> dict:
        return {"autonomous": list(self.autonomous), "expected_cost": self.expected_cost, "method": self.method}


def repeated_subtasks(ct: CompiledTask) -> list[int]:
    """Indices of switchable subtasks labelling more than one switchable node."""
    counts = np.bincount(ct.switch[ct.switch >= 0], minlength=len(ct.switchable))
    return [int(s) for s in np.flatnonzero(counts > 1)]


def _result(ct: CompiledTask, plan: np.ndarray, method: str, explored: int = 1) -> OptimumResult:
    E = np.empty(ct.n_nodes)
    plan = np.ascontiguousarray(plan, np.int8)
    K.evaluate(*kernel_args(ct), plan, E)
    auto = tuple(s for s, on in zip(ct.switchable, plan, strict=True) if on)
    return OptimumResult(auto, float(E[ct.start]), method, explored)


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
    E = np.empty(ct.n_nodes)
    choice = np.empty(ct.n_nodes, np.int8)
    undecided = np.full(len(ct.switchable), -1, np.int8)
    K.relaxed(*kernel_args(ct), undecided, E, choice)
    plan = np.zeros(len(ct.switchable), np.int8)
    for i in np.flatnonzero(ct.switch >= 0):
        plan[ct.switch[i]] = choice[i]
    return _result(ct, plan, "bellman")


def _exhaustive(ct: CompiledTask) -> OptimumResult:
    k = len(ct.switchable)
    if k > EXHAUSTIVE_MAX_K:
        raise PlanError(f"method 'exhaustive' would evaluate 2^{k} plans; it is limited to K <= {EXHAUSTIVE_MAX_K}")
    E = np.empty(ct.n_nodes)
    _, mask = K.exhaustive(*kernel_args(ct), k, ct.start, E)
    plan = np.array([(mask >> i) & 1 for i in range(k)], np.int8)
    return _result(ct, plan, "exhaustive", 1 << k)


def _branch_and_bound(ct: CompiledTask) -> OptimumResult:
    k = len(ct.switchable)
    args = kernel_args(ct)
    n = ct.n_nodes
    E = np.empty(n)
    choice = np.empty(n, np.int8)
    reach = np.zeros(n, np.int8)
    sw_nodes = np.flatnonzero(ct.switch >= 0)
    sw_of = ct.switch[sw_nodes]

    def bound(decided: np.ndarray):
        """Relaxed value, and (subtask, preferred value) to branch on, or None if feasible."""
        K.relaxed(*args, decided, E, choice)
        K.reachable(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, choice, ct.start, reach)
        live = reach[sw_nodes] == 1
        subs, ch = sw_of[live], choice[sw_nodes][live]
        undec = decided[subs] < 0
        subs, ch = subs[undec], ch[undec]
        if len(subs) == 0:
            return float(E[ct.start]), None
        ones = np.bincount(subs, weights=ch, minlength=k)
        total = np.bincount(subs, minlength=k)
        conflict = (total > 0) & (ones > 0) & (ones < total)
        if not conflict.any():
            return float(E[ct.start]), None
        # branch on the conflicting subtask with the most live nodes; try the majority value first
        s = int(np.argmax(np.where(conflict, total, -1)))
        return float(E[ct.start]), (s, 1 if ones[s] * 2 >= total[s] else 0)

    def complete(decided: np.ndarray) -> np.ndarray:
        K.relaxed(*args, decided, E, choice)
        return _plan_from_choice(ct, choice, np.where(decided >= 0, decided, 0).astype(np.int8))

    decided = np.full(k, -1, np.int8)
    best_val = np.inf
    best_plan = np.zeros(k, np.int8)
    explored = 0
    # subtasks that label one switchable node are never branched on: the relaxation decides them
    stack: list[np.ndarray] = [decided]
    while stack:
        d = stack.pop()
        explored += 1
        val, br = bound(d)
        if val > best_val or (best_val < np.inf and ties(val, best_val)):
            continue
        if br is None:
            best_val, best_plan = val, complete(d)
            continue
        s, first = br
        for v in (1 - first, first):  # pushed last is explored first
            nd = d.copy()
            nd[s] = v
            stack.append(nd)
    return _result(ct, best_plan, "branch_and_bound", explored)


METHODS: dict[str, Callable[[CompiledTask], OptimumResult]] = {
    "bellman": _bellman,
    "branch_and_bound": _branch_and_bound,
    "exhaustive": _exhaustive,
}


def optimum(task: Task, method: str = "auto") -> OptimumResult:
    """The globally optimal plan over all 2^K assignments of the switchable subtasks.

    Parameters
    ----------
    method : {"auto", "bellman", "branch_and_bound", "exhaustive"}
        ``auto`` picks ``bellman`` when no subtask labels several switchable nodes, else
        ``branch_and_bound``. The result's ``method`` says which ran.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> best = vaplan.optimum(task)
    >>> best.expected_cost <= min(lv.expected_cost for lv in vaplan.levels(task).levels) + 1e-9
    True
    """
    ct = compile_task(task)
    if method == "auto":
        method = "branch_and_bound" if repeated_subtasks(ct) else "bellman"
    try:
        fn = METHODS[method]
    except KeyError:
        raise PlanError(f"unknown optimum method {method!r}; choose from 'auto', {', '.join(map(repr, METHODS))}") from None
    return fn(ct)
