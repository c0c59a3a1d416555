"""VAP+ (thesis Alg. 3.1, Eq. 3.16-3.25): the greedy ladder of autonomy levels."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from vaplan.engine import _kernels as K
from vaplan.engine import compile_task, evaluate_plan, json_number, kernel_args, ties
from vaplan.engine._compiled import CompiledTask
from vaplan.model import Task

__all__ = ["Level", "LevelsResult", "levels", "is_convex", "optimal_level", "affected_sets"]

#: ``levels(method="incremental")`` scores candidates by their regions unless those cover more than this
#: fraction of (candidates x nodes); then full evaluations in parallel are cheaper.
DENSE_FRACTION = 0.5


@dataclass(frozen=True)
class Level:
    """One autonomy level: ``switched`` is the subtask made autonomous to reach it (None at 0)."""

    level: int
    switched: str | None
    autonomous: tuple[str, ...]  # switchable subtasks run autonomously, declaration order
    expected_cost: float  # E(start); inf when the level's plan may never finish
    success_probability: float = 1.0  # P(reach a goal) under the level's plan

    def to_dict(self) -> dict:
        return {
            "level": self.level,
            "switched": self.switched,
            "autonomous": list(self.autonomous),
            "expected_cost": json_number(self.expected_cost),
            "success_probability": self.success_probability,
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
    """Every second difference ``c[L-1] - 2 c[L] + c[L+1] >= -1e-9 * max(1, |c[L]|)`` (Lemma 1, checked).

    A curve with an infinite cost (a level that may never finish) is not convex."""
    c = list(costs)
    if not all(np.isfinite(c)):
        return False
    return all(c[i - 1] - 2 * c[i] + c[i + 1] >= -1e-9 * max(1.0, abs(c[i])) for i in range(1, len(c) - 1))


def affected_sets(task: Task, ct: CompiledTask) -> tuple[np.ndarray, np.ndarray]:
    """Per switchable subtask, the nodes whose E can change when it switches: its switchable nodes
    and their ancestors, restricted to nodes reachable from start; ascending indices (CSR layout)."""
    reach = np.zeros(ct.n_nodes, np.int8)
    K.reachable_any(ct.mode_auto, ct.mode_man, ct.mode_g0, ct.group_o0, ct.out_to, ct.start, reach)
    return K.affected_csr(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, reach,
                          len(ct.switchable))


_POOL: tuple[int, ThreadPoolExecutor] | None = None


def _thread_pool() -> ThreadPoolExecutor:
    """One shared pool for candidate scoring (created on first use; threads idle between calls).
    A forked child has none of its parent's threads, so it makes its own."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(min(os.cpu_count() or 1, 8), thread_name_prefix="vaplan-ladder"))
    return _POOL[1]


def _score_full(args, plan, cand, start, bufs, out) -> None:
    """Score candidates by full evaluations, split over threads (the kernel releases the GIL)."""
    if len(bufs) == 1 or len(cand) < 2 * len(bufs):
        K.score_candidates_full(*args, plan, cand, start, bufs[0], out)
        return
    parts = np.array_split(np.arange(len(cand)), len(bufs))
    outs = [np.empty(len(ix)) for ix in parts]
    pool = _thread_pool()
    for f in [pool.submit(K.score_candidates_full, *args, plan, cand[ix], start, buf, o)
              for ix, buf, o in zip(parts, bufs, outs, strict=True)]:
        f.result()
    for ix, o in zip(parts, outs, strict=True):
        out[ix] = o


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
    # incremental: candidates are scored by the performance-difference identity (exact where their
    # ancestors have single-group modes) or re-evaluated on their ancestor sets, or, when those regions
    # cover most of the graph, by full evaluations over threads; the winner's level cost is always
    # re-evaluated, never extrapolated.
    ct = compile_task(task)
    if ct.cyclic:
        return _result(task, _ladder_loops(ct))
    k = len(ct.switchable)
    args = kernel_args(ct)
    plan = np.zeros(k, np.int8)
    E = np.empty(ct.n_nodes)
    P = np.empty(ct.n_nodes)
    K.evaluate(*args, plan, E)
    result = [Level(0, None, (), float(E[ct.start]), _success(ct, plan, E, P))]
    if method == "incremental":
        ptr, flat = affected_sets(task, ct)
        b_ptr, b_nodes, eligible = K.between_csr(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0,
                                                 ct.out_to, ptr, flat, k)
        scratch = E.copy()
        d = np.zeros(ct.n_nodes)
        dd = np.zeros(ct.n_nodes)
        inb = np.zeros(ct.n_nodes, np.int8)
        # When the candidates' regions cover most of the graph (subtasks labelling nodes all over it),
        # scoring by region costs more than full evaluations: score them in full, on all cores.
        work = np.where(eligible == 1, np.diff(b_ptr), np.diff(ptr)).sum() if k else 0
        dense = work > DENSE_FRACTION * k * ct.n_nodes
        if dense:
            bufs = [np.empty(ct.n_nodes) for _ in range(max(1, min(os.cpu_count() or 1, 8, k)))]
    remaining = list(range(k))
    for lv in range(1, k + 1):
        cand = np.asarray(remaining, np.int64)
        out = np.empty(len(cand))
        if method == "incremental" and not dense:
            K.visit_probabilities(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, ct.out_p,
                                  plan, ct.start, d)
            K.ladder_step_fast(*args, plan, cand, ptr, flat, b_ptr, b_nodes, eligible, ct.start, E, scratch, d, dd,
                               inb, out)
        elif method == "incremental":
            _score_full(args, plan, cand, ct.start, bufs, out)
        else:  # the plain reading of Alg. 3.1: every candidate re-evaluated on the whole graph
            K.score_candidates_full(*args, plan, cand, ct.start, np.empty(ct.n_nodes), out)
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
        result.append(Level(lv, ct.switchable[s], auto, float(E[ct.start]), _success(ct, plan, E, P)))
    return _result(task, result)


def _success(ct: CompiledTask, plan: np.ndarray, E: np.ndarray, P: np.ndarray) -> float:
    """P(reach a goal) from the start under ``plan`` given its values ``E`` (graphs without loops)."""
    K.success(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_const, ct.group_o0, ct.out_to, ct.out_p,
              plan, E, P)
    return float(P[ct.start])


def _ladder_loops(ct: CompiledTask) -> list[Level]:
    """Alg. 3.1 on a graph with loops: every candidate scored by an exact evaluation of its plan
    (:func:`vaplan.engine.evaluate_plan`); the same greedy choice and tie rule."""
    k = len(ct.switchable)
    plan = np.zeros(k, np.int8)
    E, P = evaluate_plan(ct, plan)
    result = [Level(0, None, (), float(E[ct.start]), float(P[ct.start]))]
    remaining = list(range(k))
    for lv in range(1, k + 1):
        best = None
        for s in remaining:
            plan[s] = 1
            E, P = evaluate_plan(ct, plan)
            plan[s] = 0
            v = float(E[ct.start])
            if best is None or (v < best[0] and not ties(v, best[0])):
                best = (v, s, float(P[ct.start]))
        v, s, p = best
        plan[s] = 1
        remaining.remove(s)
        auto = tuple(ct.switchable[i] for i in range(k) if plan[i])
        result.append(Level(lv, ct.switchable[s], auto, v, p))
    return result


def _result(task: Task, result: list[Level]) -> LevelsResult:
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
