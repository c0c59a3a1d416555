"""VAP+ (thesis Alg. 3.1, Eq. 3.16-3.25): the greedy ladder of autonomy levels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vaplan.engine import _kernels as K
from vaplan.engine import compile_task, kernel_args, ties
from vaplan.engine._compiled import CompiledTask
from vaplan.model import Task

__all__ = ["Level", "LevelsResult", "levels", "is_convex", "optimal_level", "affected_sets"]


@dataclass(frozen=True)
class Level:
    """One autonomy level: ``switched`` is the subtask made autonomous to reach it (None at 0)."""

    level: int
    switched: str | None
    autonomous: tuple[str, ...]  # switchable subtasks run autonomously, declaration order
    expected_cost: float

    def to_dict(self) -> dict:
        return {
            "level": self.level,
            "switched": self.switched,
            "autonomous": list(self.autonomous),
            "expected_cost": self.expected_cost,
        }


@dataclass(frozen=True)
class LevelsResult:
    """The VAP+ ladder. ``to_dict()`` is the JSON of ``vaplan levels --json``."""

    task: str
    units: str | None
    subtasks: tuple[str, ...]
    fixed: dict[str, str]
    levels: tuple[Level, ...]
    optimal_level: int
    convex: bool

    @property
    def costs(self) -> np.ndarray:
        return np.array([lv.expected_cost for lv in self.levels])

    @property
    def optimal(self) -> Level:
        return self.levels[self.optimal_level]

    def to_dict(self) -> dict:
        return {
            "task": self.task,
            "units": self.units,
            "subtasks": list(self.subtasks),
            "fixed": dict(self.fixed),
            "levels": [lv.to_dict() for lv in self.levels],
            "optimal_level": self.optimal_level,
            "convex": self.convex,
        }

    def __repr__(self) -> str:
        cs = ", ".join(f"{c:.4g}" for c in self.costs)
        return f"LevelsResult(task={self.task!r}, costs=[{cs}], optimal_level={self.optimal_level}, convex={self.convex})"


def optimal_level(costs) -> int:
    """The lowest-cost level; among levels tying it, the highest."""
    costs = list(costs)
    best = min(costs)
    return max(i for i, c in enumerate(costs) if ties(c, best) or c <= best)


def is_convex(costs) -> bool:
    """Every second difference ``c[L-1] - 2 c[L] + c[L+1] >= -1e-9 * max(1, |c[L]|)`` (Lemma 1, checked)."""
    c = list(costs)
    return all(c[i - 1] - 2 * c[i] + c[i + 1] >= -1e-9 * max(1.0, abs(c[i])) for i in range(1, len(c) - 1))


def affected_sets(task: Task, ct: CompiledTask) -> tuple[np.ndarray, np.ndarray]:
    """Per switchable subtask, the nodes whose E can change when it switches: its switchable nodes
    and their ancestors, restricted to nodes reachable from start; ascending indices (CSR layout)."""
    n = ct.n_nodes
    preds: list[list[int]] = [[] for _ in range(n)]
    for i in range(n):
        ms = {int(ct.mode_auto[i]), int(ct.mode_man[i])} - {-1}
        for m in ms:
            for g in range(ct.mode_g0[m], ct.mode_g0[m + 1]):
                for o in range(ct.group_o0[g], ct.group_o0[g + 1]):
                    preds[int(ct.out_to[o])].append(i)
    reach = np.zeros(n, np.int8)
    reach[ct.start] = 1
    _mark_all_modes_reachable(ct, reach)
    ptr = [0]
    nodes: list[np.ndarray] = []
    for s in range(len(ct.switchable)):
        seen = np.zeros(n, bool)
        stack = [int(i) for i in np.flatnonzero(ct.switch == s) if reach[i]]
        for i in stack:
            seen[i] = True
        while stack:
            for p in preds[stack.pop()]:
                if not seen[p] and reach[p]:
                    seen[p] = True
                    stack.append(p)
        idx = np.flatnonzero(seen)
        nodes.append(idx)
        ptr.append(ptr[-1] + len(idx))
    flat = np.concatenate(nodes) if nodes else np.zeros(0, np.int64)
    return np.asarray(ptr, np.int64), flat.astype(np.int64)


def _mark_all_modes_reachable(ct: CompiledTask, reach: np.ndarray) -> None:
    """Reachability through *every* mode (the kernel follows one mode per node)."""
    for i in range(ct.start, -1, -1):
        if not reach[i]:
            continue
        for m in {int(ct.mode_auto[i]), int(ct.mode_man[i])} - {-1}:
            for g in range(ct.mode_g0[m], ct.mode_g0[m + 1]):
                reach[ct.out_to[ct.group_o0[g]:ct.group_o0[g + 1]]] = 1


def levels(task: Task, *, method: str = "incremental") -> LevelsResult:
    """Build all K+1 VAP+ levels (Alg. 3.1).

    Level 0 runs every switchable subtask manually. Level L+1 switches to autonomous the still-manual
    subtask whose switch gives the lowest E(start) (Eq. 3.16-3.25); ties go to the earlier declared
    subtask. The ladder goes on past the optimum to trace the whole curve.

    Parameters
    ----------
    method : {"incremental", "naive"}
        ``incremental`` re-evaluates only the nodes a candidate's switch can affect; ``naive``
        re-evaluates the whole graph for every candidate (the plain reading of Alg. 3.1).

    Examples
    --------
    >>> import vaplan, pathlib
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> res = vaplan.levels(task)
    >>> len(res.levels) == len(task.switchable) + 1
    True
    """
    if method not in ("incremental", "naive"):
        from vaplan.errors import PlanError

        raise PlanError(f"unknown levels method {method!r}; choose from 'incremental', 'naive'")
    ct = compile_task(task)
    k = len(ct.switchable)
    args = kernel_args(ct)
    plan = np.zeros(k, np.int8)
    E = np.empty(ct.n_nodes)
    K.evaluate(*args, plan, E)
    result = [Level(0, None, (), float(E[ct.start]))]
    if method == "incremental":
        ptr, flat = affected_sets(task, ct)
        scratch = E.copy()
    remaining = list(range(k))
    for lv in range(1, k + 1):
        cand = np.asarray(remaining, np.int64)
        out = np.empty(len(cand))
        if method == "incremental":
            K.ladder_step(*args, plan, cand, ptr, flat, ct.start, E, scratch, out)
        else:
            tmp = np.empty(ct.n_nodes)
            for c, s in enumerate(cand):
                plan[s] = 1
                K.evaluate(*args, plan, tmp)
                out[c] = tmp[ct.start]
                plan[s] = 0
        best = 0
        for c in range(1, len(cand)):
            if out[c] < out[best] and not ties(out[c], out[best]):
                best = c
        s = int(cand[best])
        plan[s] = 1
        remaining.remove(s)
        if method == "incremental":
            K.evaluate_subset(*args, plan, flat[ptr[s]:ptr[s + 1]], E)
            scratch[:] = E
        else:
            K.evaluate(*args, plan, E)
        auto = tuple(ct.switchable[i] for i in range(k) if plan[i])
        result.append(Level(lv, ct.switchable[s], auto, float(E[ct.start])))
    costs = [r.expected_cost for r in result]
    return LevelsResult(
        task=task.name,
        units=task.units,
        subtasks=tuple(task.subtasks),
        fixed=dict(task.fixed_subtasks),
        levels=tuple(result),
        optimal_level=optimal_level(costs),
        convex=is_convex(costs),
    )
