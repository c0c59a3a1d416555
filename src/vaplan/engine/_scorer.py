"""The VAP+ ladder's candidate scores (Alg. 3.1, Eq. 3.16-3.25) on any graph, as one engine object.

:func:`ladder_scorer` picks, once per compiled task, how candidates are scored; the planner then
asks it once per level: :meth:`LadderScorer.scores` (E(start) of the plan with each candidate
switched, E only), :meth:`LadderScorer.commit` (the winner switched) and :meth:`LadderScorer.level`
(the plan's E(start) and success probability, exact).

- Graphs without loops (:class:`_AcyclicScorer`): ``incremental`` scores a candidate by the
  performance-difference identity where its ancestors have single-group modes (exact there), else by
  re-evaluating its ancestor set; when those regions cover most of the graph
  (:data:`DENSE_FRACTION`), every candidate of a level at once in one sweep (``score_batch``: a
  row of candidates per node, vectorised), the candidates split over threads. ``naive`` re-evaluates
  the whole graph per candidate (the plain reading of Alg. 3.1).
- Loops that are restarts to the start and retries in place (:class:`_RestartScorer`): the acyclic
  scorer on the graph cut at the start (:mod:`vaplan.engine._cut`), twice, with the restart node
  worth 0 and ``X``; ``E(start) = a / (1 - b)``.
- Other loops (:class:`_LoopScorer`): each candidate by an exact E-only solve of its plan.

Every candidate's score and every level's cost is computed with the same operations as a full
evaluation of that plan, so the ladder is the same whichever scorer runs.
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from vaplan.engine import _kernels as K
from vaplan.engine._compiled import CompiledTask
from vaplan.engine._cut import restart_cut

__all__ = ["LadderScorer", "ladder_scorer", "affected_sets", "DENSE_FRACTION"]

#: The incremental scorer scores candidates by their regions unless those cover more than this fraction
#: of (candidates x nodes); then all candidates at once in one sweep (``score_batch``) are cheaper.
DENSE_FRACTION = 0.5


def affected_sets(ct: CompiledTask) -> tuple[np.ndarray, np.ndarray]:
    """Per switchable subtask (CSR rows), its switchable nodes and their ancestors reachable from the
    start, ascending: the nodes whose E its switch can change (what the incremental scorer
    re-evaluates; :func:`vaplan.planners.affected_sets` documents it)."""
    reach = np.zeros(ct.n_nodes, np.int8)
    K.reachable_any(ct.mode_auto, ct.mode_man, ct.mode_g0, ct.group_o0, ct.out_to, ct.start, reach)
    return K.affected_csr(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, reach,
                          len(ct.switchable))


_POOL: tuple[int, ThreadPoolExecutor] | None = None


def _threads() -> int:
    return max(1, min(os.cpu_count() or 1, 8))


def _thread_pool() -> ThreadPoolExecutor:
    """One shared pool for candidate scoring (created on first use; threads idle between calls).
    A forked child has none of its parent's threads, so it makes its own."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(_threads(), thread_name_prefix="vaplan-ladder"))
    return _POOL[1]


def _spans(ct: CompiledTask) -> int:
    """The sum over switchable subtasks of the span of evaluation indices their nodes cover: a bound on
    the nodes the incremental scorer's regions hold (a region lies between its subtask's nodes)."""
    sw = np.flatnonzero(ct.switch >= 0)
    k = len(ct.switchable)
    lo = np.full(k, ct.n_nodes, np.int64)
    hi = np.full(k, -1, np.int64)
    np.minimum.at(lo, ct.switch[sw], sw)
    np.maximum.at(hi, ct.switch[sw], sw)
    used = hi >= 0
    return int((hi[used] - lo[used] + 1).sum())


class LadderScorer:
    """Alg. 3.1's candidate scores on one compiled task, kept current as the plan grows."""

    def scores(self, plan: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """E(start) of ``plan`` with each candidate subtask of ``cand`` switched to autonomous."""
        raise NotImplementedError

    def commit(self, plan: np.ndarray, s: int) -> None:
        """``plan`` now has subtask ``s`` switched (it was 0 before)."""

    def level(self, plan: np.ndarray) -> tuple[float, float]:
        """``(E(start), P(reach a goal))`` of ``plan`` (the last committed one), exact."""
        raise NotImplementedError


def ladder_scorer(ct: CompiledTask, method: str = "incremental") -> LadderScorer:
    """The scorer for ``ct`` (see the module docstring).

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    method : {"incremental", "naive"}, default "incremental"
        ``naive`` re-evaluates the whole graph for every candidate (the plain reading of Alg. 3.1);
        on graphs with loops other than restarts and retries in place both score each candidate by
        an exact solve.

    Returns
    -------
    LadderScorer
    """
    if not ct.cyclic:
        return _AcyclicScorer(ct, method)
    cut = restart_cut(ct)
    return _LoopScorer(ct) if cut is None else _RestartScorer(ct, cut, method)


class _AcyclicScorer(LadderScorer):
    """Candidate scores on a graph without loops, and the plan's values E (kept current by
    :meth:`commit`, the same bits as a full evaluation)."""

    def __init__(self, ct: CompiledTask, method: str):
        self.ct = ct
        self.method = method
        k = len(ct.switchable)
        self.args = ct.arrays
        self.E = np.empty(ct.n_nodes)
        K.evaluate(self.args, np.zeros(k, np.int8), self.E)
        self.P = np.empty(ct.n_nodes)
        self.dense = False
        if method == "incremental":
            # When the candidates' regions cover most of the graph (subtasks labelling nodes all over it),
            # scoring by region costs more than one sweep over every candidate at once. A region lies
            # between its subtask's first and last node in the evaluation order: when those spans
            # already cover most of the graph, the regions are not worth building.
            limit = DENSE_FRACTION * k * ct.n_nodes
            self.dense = k > 0 and _spans(ct) > limit
            if not self.dense:
                self.ptr, self.flat = affected_sets(ct)
                self.b_ptr, self.b_nodes, self.eligible = K.between_csr(
                    ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, self.ptr, self.flat, k)
                work = np.where(self.eligible == 1, np.diff(self.b_ptr), np.diff(self.ptr)).sum() if k else 0
                self.dense = bool(work > limit)
                self.scratch = self.E.copy()
                self.d = np.zeros(ct.n_nodes)
                self.dd = np.zeros(ct.n_nodes)
                self.inb = np.zeros(ct.n_nodes, np.int8)
            if self.dense:
                self.parts = max(1, min(_threads(), k // 4))
                width = -(-k // self.parts)
                self.bufs = [np.empty(ct.n_nodes * width) for _ in range(self.parts)]
                self.gts = [np.empty(width) for _ in range(self.parts)]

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
            self._batch(plan, cand, out)
        else:  # the plain reading of Alg. 3.1: every candidate re-evaluated on the whole graph
            K.score_candidates_full(args, plan, cand, ct.start, np.empty(ct.n_nodes), out)
        return out

    def _batch(self, plan: np.ndarray, cand: np.ndarray, out: np.ndarray) -> None:
        """Every candidate in one sweep (``score_batch``), split over threads (the kernel releases the GIL)."""
        n = self.ct.n_nodes
        parts = [ix for ix in np.array_split(np.arange(len(cand)), self.parts) if len(ix)]

        def part(j: int, ix: np.ndarray) -> None:
            ST = self.bufs[j][:n * len(ix)].reshape(n, len(ix))
            o = np.empty(len(ix))
            K.score_batch(self.args, plan, cand[ix], self.ct.start, ST, o, self.gts[j])
            out[ix] = o

        if len(parts) == 1:
            part(0, parts[0])
            return
        pool = _thread_pool()
        for f in [pool.submit(part, j, ix) for j, ix in enumerate(parts)]:
            f.result()

    def commit(self, plan: np.ndarray, s: int) -> None:
        if self.method == "incremental" and not self.dense:
            K.evaluate_subset(self.args, plan, self.flat[self.ptr[s]:self.ptr[s + 1]], self.E)
            self.scratch[:] = self.E
        else:
            K.evaluate(self.args, plan, self.E)

    def level(self, plan: np.ndarray) -> tuple[float, float]:
        ct = self.ct
        K.success(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_const, ct.group_o0, ct.out_to, ct.out_p,
                  plan, self.E, self.P)
        return self.value, float(self.P[ct.start])


class _RestartScorer(LadderScorer):
    """Alg. 3.1 on a graph whose loops are restarts (and retries in place): the acyclic scorer runs on
    the cut graph twice, with the restart node worth 0 and ``X``; per candidate ``f(0) = a``,
    ``f(X) = a + b X`` and ``E(start) = a / (1 - b)`` (``inf`` when ``b >= 1``: it never finishes).
    Each level's own cost and success probability are the loop solver's, exact."""

    def __init__(self, ct: CompiledTask, cut: CompiledTask, method: str):
        self.ct = ct
        scale = float(np.max(ct.mode_cost, initial=0.0) + np.max(ct.group_const, initial=0.0))
        self.X = 2.0 ** 20 * max(1.0, scale)
        cut_x = dataclasses.replace(cut, mode_cost=cut.mode_cost.copy())
        cut_x.mode_cost[-1] = self.X
        self.s0, self.s1 = _AcyclicScorer(cut, method), _AcyclicScorer(cut_x, method)

    def scores(self, plan: np.ndarray, cand: np.ndarray) -> np.ndarray:
        a, f1 = self.s0.scores(plan, cand), self.s1.scores(plan, cand)
        with np.errstate(invalid="ignore", divide="ignore"):
            b = (f1 - a) / self.X
            return np.where(np.isfinite(a) & (b < 1.0), a / (1.0 - b), np.inf)

    def commit(self, plan: np.ndarray, s: int) -> None:
        self.s0.commit(plan, s)
        self.s1.commit(plan, s)

    def level(self, plan: np.ndarray) -> tuple[float, float]:
        return _exact_level(self.ct, plan)


class _LoopScorer(LadderScorer):
    """Alg. 3.1 on a graph with other loops: every candidate scored by an exact solve of its plan,
    E only (:func:`vaplan.engine.evaluate_costs`; the level's own solve adds P)."""

    def __init__(self, ct: CompiledTask):
        self.ct = ct

    def scores(self, plan: np.ndarray, cand: np.ndarray) -> np.ndarray:
        from vaplan.engine._ssp import evaluate

        out = np.empty(len(cand))
        p = plan.copy()
        for j, s in enumerate(cand.tolist()):
            p[s] = 1
            out[j] = evaluate(self.ct, p, success=False)[0][self.ct.start]
            p[s] = 0
        return out

    def level(self, plan: np.ndarray) -> tuple[float, float]:
        return _exact_level(self.ct, plan)


def _exact_level(ct: CompiledTask, plan: np.ndarray) -> tuple[float, float]:
    from vaplan.engine._ssp import evaluate

    E, P = evaluate(ct, plan)
    assert P is not None
    return float(E[ct.start]), float(P[ct.start])
