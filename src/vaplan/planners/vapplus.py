"""VAP+ (thesis Alg. 3.1, Eq. 3.16-3.25): the greedy ladder of autonomy levels."""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vaplan._checks import clamp_probability
from vaplan.engine import (
    CompiledTask,
    KernelArrays,
    compile_task,
    evaluate_plan,
    json_number,
    ties,
)
from vaplan.engine import kernels as K
from vaplan.engine.thesis import reading
from vaplan.model import Task

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.planners.optimum import OptimumResult

__all__ = ["Level", "LevelsResult", "levels", "ladder", "is_convex", "optimal_level", "affected_sets",
           "OPTIMUM_MAX_REPEATED"]

#: ``levels(with_optimum="auto")`` computes the global optimum unless more subtasks than this repeat
#: at several switchable nodes (branch and bound is exact but can then take long).
OPTIMUM_MAX_REPEATED = 16

#: ``levels(method="incremental")`` scores candidates by their regions unless those cover more than this
#: fraction of (candidates x nodes); then full evaluations in parallel are cheaper.
DENSE_FRACTION = 0.5


@dataclass(frozen=True)
class Level:
    """One autonomy level of the VAP+ ladder (Alg. 3.1).

    Attributes
    ----------
    level : int
        The level, 0 (everything manual) to K.
    switched : str or None
        The subtask made autonomous to reach this level (None at level 0).
    autonomous : tuple of str
        The subtasks autonomous at this level.
    expected_cost : float
        E(start) of the level's plan (``inf``: it may never finish).
    success_probability : float
        The probability of reaching a goal under the plan.
    """

    level: int
    switched: str | None
    autonomous: tuple[str, ...]  # switchable subtasks run autonomously, declaration order
    expected_cost: float  # E(start); inf when the level's plan may never finish
    success_probability: float = 1.0  # P(reach a goal) under the level's plan

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    def to_dict(self) -> dict:
        """One entry of ``levels`` in ``vaplan levels --json``.

        Returns
        -------
        dict
            Keys ``level``, ``switched``, ``autonomous``, ``expected_cost`` (``null`` when infinite)
            and ``success_probability``.
        """
        return {
            "level": self.level,
            "switched": self.switched,
            "autonomous": list(self.autonomous),
            "expected_cost": json_number(self.expected_cost),
            "success_probability": self.success_probability,
        }


@dataclass(frozen=True)
class LevelsResult:
    """The VAP+ ladder (Alg. 3.1). ``to_dict()`` is the JSON of ``vaplan levels --json``.

    Attributes
    ----------
    task : str
        The task's name.
    units : str or None
        The cost units the task declares.
    subtasks : tuple of str
        The switchable subtasks the ladder ranges over.
    fixed : dict of str to str
        Subtasks held fixed (name -> ``"autonomous"`` or ``"manual"``).
    levels : tuple of Level
        The K+1 levels, level 0 first.
    optimal_level : int
        The level with the lowest expected cost.
    convex : bool
        Whether the expected cost falls then rises along the ladder (one minimum).
    semantics : {"finish", "thesis"}
        The reading of the task file that produced it (:mod:`vaplan.engine.thesis`).
    global_optimum : OptimumResult or None
        The exact optimum over all 2^K plans, when :func:`levels` was asked for it.
    """

    task: str
    units: str | None
    subtasks: tuple[str, ...]
    fixed: dict[str, str]
    levels: tuple[Level, ...]
    optimal_level: int
    convex: bool
    semantics: str = "finish"
    global_optimum: OptimumResult | None = dataclasses.field(default=None, repr=False)

    @property
    def greedy_gap(self) -> float | None:
        """E of the optimal level minus the global optimum's (0 when they are equal, also when both
        plans never finish); None without :attr:`global_optimum`."""
        if self.global_optimum is None:
            return None
        a, b = self.optimal.expected_cost, self.global_optimum.expected_cost
        return 0.0 if a == b else a - b

    @property
    def costs(self) -> np.ndarray:
        return np.array([lv.expected_cost for lv in self.levels])

    @property
    def optimal(self) -> Level:
        return self.levels[self.optimal_level]

    def to_dict(self) -> dict:
        """The JSON of ``vaplan levels --json``.

        Returns
        -------
        dict
            Keys ``task``, ``units``, ``subtasks``, ``fixed``, ``levels`` (a list of
            :meth:`Level.to_dict`), ``optimal_level``, ``convex``, ``semantics``, ``global_optimum``
            (:meth:`OptimumResult.to_dict`, ``null`` when not computed) and ``greedy_gap`` (``null``
            when not computed, or when the plans' costs cannot be subtracted).
        """
        gap = self.greedy_gap
        return {
            "task": self.task,
            "units": self.units,
            "subtasks": list(self.subtasks),
            "fixed": dict(self.fixed),
            "levels": [lv.to_dict() for lv in self.levels],
            "optimal_level": self.optimal_level,
            "convex": self.convex,
            "semantics": self.semantics,
            "global_optimum": None if self.global_optimum is None else self.global_optimum.to_dict(),
            "greedy_gap": None if gap is None or not np.isfinite(gap) else float(gap),
        }

    def __repr__(self) -> str:
        cs = ", ".join(f"{c:.4g}" for c in self.costs)
        return f"LevelsResult(task={self.task!r}, costs=[{cs}], optimal_level={self.optimal_level}, convex={self.convex})"


def optimal_level(costs) -> int:
    """The lowest-cost level; among levels tying it, the highest.

    Parameters
    ----------
    costs : sequence of float
        E(start) per level, level 0 first.

    Returns
    -------
    int
        The optimal level.

    Examples
    --------
    >>> from vaplan.planners import optimal_level
    >>> optimal_level([10.0, 6.0, 6.0, 7.0])
    2
    """
    costs = list(costs)
    best = min(costs)
    return max(i for i, c in enumerate(costs) if ties(c, best) or c <= best)


def is_convex(costs) -> bool:
    """Whether a level curve is convex (Lemma 1, checked).

    Every second difference must satisfy ``c[L-1] - 2 c[L] + c[L+1] >= -1e-9 * max(1, |c[L]|)``;
    a curve with an infinite cost (a level that may never finish) is not convex.

    Parameters
    ----------
    costs : sequence of float
        E(start) per level, level 0 first.

    Returns
    -------
    bool

    Examples
    --------
    >>> from vaplan.planners import is_convex
    >>> is_convex([10.0, 6.0, 5.0, 7.0]), is_convex([10.0, 6.0, 8.0, 7.0])
    (True, False)
    """
    c = list(costs)
    if not all(np.isfinite(c)):
        return False
    return all(c[i - 1] - 2 * c[i] + c[i + 1] >= -1e-9 * max(1.0, abs(c[i])) for i in range(1, len(c) - 1))


def affected_sets(task: Task | None, ct: CompiledTask) -> tuple[np.ndarray, np.ndarray]:
    """Per switchable subtask, the nodes whose E can change when it switches.

    These are its switchable nodes and their ancestors, restricted to nodes reachable from start
    (what the incremental scorer of Alg. 3.1 re-evaluates).

    Parameters
    ----------
    task : Task or None
        The task (not read: ``ct`` holds all that is needed).
    ct : CompiledTask
        ``task`` compiled.

    Returns
    -------
    indptr : numpy.ndarray
        CSR row pointers, one row per switchable subtask.
    indices : numpy.ndarray
        Node indices (evaluation order), ascending within each row.
    """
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


def _score_full(args: KernelArrays, plan, cand, start, bufs, out) -> None:
    """Score candidates by full evaluations, split over threads (the kernel releases the GIL)."""
    if len(bufs) == 1 or len(cand) < 2 * len(bufs):
        K.score_candidates_full(args, plan, cand, start, bufs[0], out)
        return
    parts = np.array_split(np.arange(len(cand)), len(bufs))
    outs = [np.empty(len(ix)) for ix in parts]
    pool = _thread_pool()

    def part(ix: np.ndarray, buf: np.ndarray, o: np.ndarray) -> None:
        K.score_candidates_full(args, plan, cand[ix], start, buf, o)

    for f in [pool.submit(part, ix, buf, o) for ix, buf, o in zip(parts, bufs, outs, strict=True)]:
        f.result()
    for ix, o in zip(parts, outs, strict=True):
        out[ix] = o


def levels(task: Task, *, method: str = "incremental", semantics: str = "finish",
           with_optimum: bool | str = False) -> LevelsResult:
    """Build all K+1 VAP+ levels (Alg. 3.1).

    Level 0 runs every switchable subtask manually. Level L+1 switches to autonomous the still-manual
    subtask whose switch gives the lowest E(start) (Eq. 3.16-3.25); ties go to the earlier declared
    subtask. The ladder goes on past the optimum to trace the whole curve.

    Parameters
    ----------
    task : Task
        The task.
    method : {"incremental", "naive"}, default "incremental"
        ``incremental`` re-evaluates only the nodes a candidate's switch can affect; ``naive``
        re-evaluates the whole graph for every candidate (the plain reading of Alg. 3.1).
    semantics : {"finish", "thesis"}, default "finish"
        The reading of the file (see :func:`vaplan.expected_cost`): ``thesis`` ends every failure
        at a constant cost, as Eq. 3.11-3.15 are printed (:mod:`vaplan.engine.thesis`).
    with_optimum : bool or "auto", default False
        Also compute the exact global optimum (:func:`vaplan.optimum`) for
        :attr:`LevelsResult.global_optimum` and the greedy gap; ``"auto"`` does so unless more than
        :data:`OPTIMUM_MAX_REPEATED` subtasks repeat at several switchable nodes (what ``vaplan
        levels`` does).

    Returns
    -------
    LevelsResult
        The K+1 levels, the optimal level and whether the curve is convex; with
        ``with_optimum="auto"``, ``to_dict()`` is the JSON of ``vaplan levels --json``.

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
    if with_optimum not in (True, False, "auto"):
        from vaplan.errors import PlanError

        raise PlanError(f"with_optimum must be True, False or 'auto', got {with_optimum!r}")
    given = task
    task = reading(task, semantics)
    ct = compile_task(task)
    res = _result(task, ladder(ct, method=method), semantics)
    if with_optimum:
        from vaplan.planners.optimum import optimum, repeated_subtasks

        if with_optimum is True or len(repeated_subtasks(ct)) <= OPTIMUM_MAX_REPEATED:
            res = dataclasses.replace(res, global_optimum=optimum(given, semantics=semantics))
    return res


def ladder(ct: CompiledTask, *, method: str = "incremental") -> list[Level]:
    """The K+1 levels of Alg. 3.1 on a compiled task.

    What :func:`levels` lists, for callers that keep compiled arrays of their own, such as
    :class:`vaplan.analysis.OnlinePlanner`. Graphs without loops use the incremental scorer;
    graphs whose loops are restarts to the start and retries in place are cut at the start
    (:func:`restart_cut`); other loops score every candidate by an exact evaluation.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    method : {"incremental", "naive"}, default "incremental"
        How candidates are scored (see :func:`levels`).

    Returns
    -------
    list of Level
        Level 0 (all manual) to level K.
    """
    if ct.cyclic:
        cut = restart_cut(ct)
        return _ladder_loops(ct) if cut is None else _ladder_restarts(ct, cut, method)
    k = len(ct.switchable)
    plan = np.zeros(k, np.int8)
    P = np.empty(ct.n_nodes)
    sc = _Scorer(ct, method)
    result = [Level(0, None, (), sc.value, _success(ct, plan, sc.E, P))]
    remaining = list(range(k))
    for lv in range(1, k + 1):
        cand = np.asarray(remaining, np.int64)
        out = sc.scores(plan, cand)
        s = int(cand[_first_lowest(out)])
        plan[s] = 1
        remaining.remove(s)
        sc.commit(plan, s)
        auto = tuple(ct.switchable[i] for i in range(k) if plan[i])
        result.append(Level(lv, ct.switchable[s], auto, sc.value, _success(ct, plan, sc.E, P)))
    return result


def _first_lowest(out) -> int:
    """The greedy choice (Eq. 3.25): the first candidate unless a later one is lower beyond the tie rule."""
    best = 0
    for c in range(1, len(out)):
        if out[c] < out[best] and not ties(out[c], out[best]):
            best = c
    return best


class _Scorer:
    """Alg. 3.1's candidate scores on a graph without loops: E(start) with each candidate switched,
    given the plan, and the values E of the plan itself (kept current by :meth:`commit`)."""

    def __init__(self, ct: CompiledTask, method: str):
        self.ct = ct
        self.method = method
        k = len(ct.switchable)
        self.args = ct.arrays
        self.E = np.empty(ct.n_nodes)
        K.evaluate(self.args, np.zeros(k, np.int8), self.E)
        self.dense = False
        if method == "incremental":
            self.ptr, self.flat = affected_sets(None, ct)
            self.b_ptr, self.b_nodes, self.eligible = K.between_csr(
                ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, self.ptr, self.flat, k)
            self.scratch = self.E.copy()
            self.d = np.zeros(ct.n_nodes)
            self.dd = np.zeros(ct.n_nodes)
            self.inb = np.zeros(ct.n_nodes, np.int8)
            # When the candidates' regions cover most of the graph (subtasks labelling nodes all over it),
            # scoring by region costs more than full evaluations: score them in full, on all cores.
            work = np.where(self.eligible == 1, np.diff(self.b_ptr), np.diff(self.ptr)).sum() if k else 0
            self.dense = work > DENSE_FRACTION * k * ct.n_nodes
            if self.dense:
                self.bufs = [np.empty(ct.n_nodes) for _ in range(max(1, min(os.cpu_count() or 1, 8, k)))]

    @property
    def value(self) -> float:
        return float(self.E[self.ct.start])

    def scores(self, plan: np.ndarray, cand: np.ndarray) -> np.ndarray:
        ct, args = self.ct, self.args
        out = np.empty(len(cand))
        if self.method == "incremental" and not self.dense:
            K.visit_probabilities(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, ct.out_p,
                                  plan, ct.start, self.d)
            K.ladder_step_fast(args, plan, cand, self.ptr, self.flat, self.b_ptr, self.b_nodes, self.eligible,
                               ct.start, self.E, self.scratch, self.d, self.dd, self.inb, out)
        elif self.method == "incremental":
            _score_full(args, plan, cand, ct.start, self.bufs, out)
        else:  # the plain reading of Alg. 3.1: every candidate re-evaluated on the whole graph
            K.score_candidates_full(args, plan, cand, ct.start, np.empty(ct.n_nodes), out)
        return out

    def commit(self, plan: np.ndarray, s: int) -> None:
        """``plan`` now has ``s`` switched: bring E up to date."""
        if self.method == "incremental":
            K.evaluate_subset(self.args, plan, self.flat[self.ptr[s]:self.ptr[s + 1]], self.E)
            self.scratch[:] = self.E
        else:
            K.evaluate(self.args, plan, self.E)


def restart_layout(ct: CompiledTask, *, drop_zero: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Which outcomes :func:`restart_cut` folds and which it keeps.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    drop_zero : bool, default True
        Leave out outcomes of probability 0 (what :func:`restart_cut` does). ``False`` keeps them
        (retries in place are then found by their target alone): a layout that stays valid while
        probabilities change, for callers that patch the cut's arrays.

    Returns
    -------
    (owner, retry, keep) or None
        Per outcome of ``ct``: its group, whether it is a retry in place, whether the cut keeps it;
        ``None`` when a mode has several groups (or there are no nodes).
    """
    if ct.n_nodes == 0 or (np.diff(ct.mode_g0) != 1).any():
        return None
    n_groups = len(ct.group_const)
    owner = np.repeat(np.arange(n_groups), np.diff(ct.group_o0))
    # the node of each group, to find self-loops
    gnode = np.full(n_groups, -1, np.int64)
    for modes in (ct.mode_auto, ct.mode_man):
        live = np.flatnonzero(modes >= 0)
        gnode[ct.mode_g0[modes[live]]] = live
    to, p = ct.out_to, ct.out_p
    retry = (to == gnode[owner]) & (to != ct.start)
    if not drop_zero:
        return owner, retry, ~retry
    retry &= p > 0
    return owner, retry, ~retry & (p > 0)


def restart_values(ct: CompiledTask, owner: np.ndarray, retry: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                                     np.ndarray]:
    """The values :func:`restart_cut` gives its groups and outcomes, retries in place folded.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    owner, retry : numpy.ndarray
        From :func:`restart_layout`.

    Returns
    -------
    retry_mass : numpy.ndarray
        Per group, the probability ``s`` of its retries in place (the cut exists only if all are < 1).
    group_const : numpy.ndarray
        Per group, ``(mu + c) / (1 - s) - mu`` where ``s > 0``, else its constant ``c``.
    out_p : numpy.ndarray
        Per outcome of ``ct``, ``p / (1 - s)`` (the cut keeps those :func:`restart_layout` keeps).
    """
    n_groups = len(ct.group_const)
    p = ct.out_p
    s_mass = np.bincount(owner[retry], weights=p[retry], minlength=n_groups)
    gmode = np.repeat(np.arange(len(ct.mode_cost)), np.diff(ct.mode_g0))
    mu = ct.mode_cost[gmode]
    with np.errstate(divide="ignore", invalid="ignore"):  # a group that only retries itself: no cut
        scale = 1.0 / (1.0 - s_mass)
        const = np.where(s_mass > 0, (mu + ct.group_const) * scale - mu, ct.group_const)
        return s_mass, const, p * scale[owner]


def restart_cut(ct: CompiledTask, *, drop_zero: bool = True) -> CompiledTask | None:
    """The graph with loops cut at the start, when its only loops are restarts and retries in place.

    Every edge into the start goes to a new fixed node (index 0, no outcomes) whose cost stands for
    ``x = E(start)``; a retry in place (a self-loop with probability ``s``) is folded into its group
    (its constant becomes ``(mu + c) / (1 - s) - mu``, its other outcomes scaled by ``1 / (1 - s)``).
    The result has no loops, so under any plan ``E(start) = f(x)`` with ``f`` affine (single-group
    modes): two evaluations give ``f`` and ``E(start) = f(0) / (1 - f'(x))``. ``None`` when another
    loop remains, a mode has several groups or a group only retries itself. With
    ``drop_zero=False`` outcomes of probability 0 stay in the cut (see :func:`restart_layout`)."""
    layout = restart_layout(ct, drop_zero=drop_zero)
    if layout is None:
        return None
    owner, retry, keep = layout
    s_mass, const, out_p = restart_values(ct, owner, retry)
    if (s_mass >= 1.0).any():
        return None
    n_modes = len(ct.mode_cost)
    n_groups = len(ct.group_const)
    new_to = np.where(ct.out_to == ct.start, -1, ct.out_to) + 1
    counts = np.bincount(owner[keep], minlength=n_groups)
    group_o0 = np.zeros(n_groups + 2, np.int64)
    np.cumsum(counts, out=group_o0[1:n_groups + 1])
    group_o0[-1] = group_o0[-2]
    mode_auto = np.concatenate([[n_modes], ct.mode_auto]).astype(np.int64)
    mode_man = np.concatenate([[n_modes], ct.mode_man]).astype(np.int64)
    out = CompiledTask(
        ids=("<restart>", *ct.ids), index={}, start=ct.start + 1, switchable=ct.switchable,
        mode_auto=mode_auto, mode_man=mode_man, switch=np.concatenate([[-1], ct.switch]).astype(np.int64),
        mode_cost=np.append(ct.mode_cost, 0.0), mode_g0=np.append(ct.mode_g0, ct.mode_g0[-1] + 1),
        group_const=np.append(const, 0.0), group_o0=group_o0, out_to=new_to[keep],
        out_p=out_p[keep], fail_out=np.full(n_groups + 1, -1, np.int64), cyclic=False)
    if K.has_loop(out.mode_auto, out.mode_man, out.mode_g0, out.group_o0, out.out_to):
        return None
    return out


def _score_pair(sc: _Scorer, plan: np.ndarray, cand: np.ndarray, X: float) -> tuple[np.ndarray, np.ndarray]:
    """Each candidate's E(start) on the cut graph for ``x = 0`` and ``x = X``, split over threads."""
    out0, out1 = np.empty(len(cand)), np.empty(len(cand))
    n = sc.ct.n_nodes
    parts = np.array_split(np.arange(len(cand)), len(sc.bufs)) if len(cand) >= 2 * len(sc.bufs) else [
        np.arange(len(cand))]
    results = [(ix, np.empty(len(ix)), np.empty(len(ix))) for ix in parts]

    def job(ix, o0, o1):
        K.score_candidates_pair(sc.args, plan, cand[ix], sc.ct.start, X, np.empty(n), np.empty(n), o0, o1)

    if len(results) == 1:
        job(*results[0])
    else:
        pool = _thread_pool()
        for f in [pool.submit(job, *r) for r in results]:
            f.result()
    for ix, o0, o1 in results:
        out0[ix], out1[ix] = o0, o1
    return out0, out1


def _ladder_restarts(ct: CompiledTask, cut: CompiledTask, method: str) -> list[Level]:
    """Alg. 3.1 on a graph whose loops are restarts (and retries in place): the acyclic scorer runs
    on :func:`restart_cut` twice, with the restart node worth 0 and ``X``; per candidate
    ``f(0) = a``, ``f(X) = a + b X`` and ``E(start) = a / (1 - b)`` (``inf`` when ``b >= 1``: it
    never finishes). Each level's own cost and success probability are the loop solver's, exact."""
    k = len(ct.switchable)
    scale = float(np.max(ct.mode_cost, initial=0.0) + np.max(ct.group_const, initial=0.0))
    X = 2.0 ** 20 * max(1.0, scale)
    cut_x = dataclasses.replace(cut, mode_cost=cut.mode_cost.copy())
    cut_x.mode_cost[-1] = X
    s0, s1 = _Scorer(cut, method), _Scorer(cut_x, method)
    plan = np.zeros(k, np.int8)
    E, P = evaluate_plan(ct, plan)
    result = [Level(0, None, (), float(E[ct.start]), float(P[ct.start]))]
    remaining = list(range(k))
    with np.errstate(invalid="ignore", divide="ignore"):
        for lv in range(1, k + 1):
            cand = np.asarray(remaining, np.int64)
            if s0.dense:  # full evaluations: both values of x in one sweep per candidate
                a, f1 = _score_pair(s0, plan, cand, X)
            else:
                a, f1 = s0.scores(plan, cand), s1.scores(plan, cand)
            b = (f1 - a) / X
            out = np.where(np.isfinite(a) & (b < 1.0), a / (1.0 - b), np.inf)
            s = int(cand[_first_lowest(out)])
            plan[s] = 1
            remaining.remove(s)
            s0.commit(plan, s)
            s1.commit(plan, s)
            E, P = evaluate_plan(ct, plan)
            auto = tuple(ct.switchable[i] for i in range(k) if plan[i])
            result.append(Level(lv, ct.switchable[s], auto, float(E[ct.start]), float(P[ct.start])))
    return result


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
        assert best is not None  # remaining is not empty
        v, s, p = best
        plan[s] = 1
        remaining.remove(s)
        auto = tuple(ct.switchable[i] for i in range(k) if plan[i])
        result.append(Level(lv, ct.switchable[s], auto, v, p))
    return result


def _result(task: Task, result: list[Level], semantics: str = "finish") -> LevelsResult:
    costs = [r.expected_cost for r in result]
    return LevelsResult(
        task=task.name,
        units=task.units,
        subtasks=tuple(task.subtasks),
        fixed=dict(task.fixed_subtasks),
        levels=tuple(result),
        optimal_level=optimal_level(costs),
        convex=is_convex(costs),
        semantics=semantics,
    )
