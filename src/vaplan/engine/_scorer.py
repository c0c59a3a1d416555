"""The VAP+ ladder's candidate scores (Alg. 3.1, Eq. 3.16-3.25) on any graph, as one engine object.

:func:`ladder_scorer` picks, once per compiled task, how candidates are scored; the planner then
asks it once per level: :meth:`LadderScorer.scores` (E(start) of the plan with each candidate
switched, E only), :meth:`LadderScorer.commit` (the winner switched) and :meth:`LadderScorer.level`
(the plan's E(start) and success probability).

- Graphs without loops (:class:`_AcyclicScorer`): ``incremental`` scores a candidate by the
  performance-difference identity where its ancestors have single-group modes (exact there), else by
  re-evaluating its ancestor set; when those regions cover most of the graph
  (:data:`DENSE_FRACTION`), every candidate's values are kept at once (:class:`_Columns`: a column
  per candidate, a row of candidates per node swept by ``batch_rows``, vectorised); a commit
  recomputes only the rows the winner's switch can change (its nodes and their ancestors), and its
  column is the new plan's E. P is kept the same way: recomputed at those rows. ``naive``
  re-evaluates the whole graph per candidate (the plain reading of Alg. 3.1).
- Loops that are restarts to the start and retries in place (:class:`_RestartScorer`): the acyclic
  scorer on the graph cut at the start (:mod:`vaplan.engine._cut`) with the restart node worth 0 and
  ``X`` (dense: two copies of every column, one sweep); ``E(start) = a / (1 - b)``.
- Other loops (:class:`_LoopScorer`): each candidate by an exact E-only solve of its plan.

Every candidate's score is computed with the same operations as a full evaluation of its plan (on
the cut graph for restarts), so the ladder is the same whichever scorer runs; so is every level's
cost, except a dense restart ladder's, which is the winner's ``a / (1 - b)`` (the loop solver's up to
rounding).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from vaplan.engine import _kernels as K
from vaplan.engine._compiled import CompiledTask
from vaplan.engine._cut import CUT_MARGIN, restart_cut

__all__ = ["LadderScorer", "ladder_scorer", "affected_sets", "DENSE_FRACTION"]

#: The incremental scorer scores candidates by their regions unless those cover more than this fraction
#: of (candidates x nodes); then every candidate's values at once (:class:`_Columns`) are cheaper.
DENSE_FRACTION = 0.5

#: The most memory the dense scorer's columns (nodes x candidates doubles) may take; past it the
#: candidates are scored by their regions whatever they cover.
DENSE_MAX_BYTES = 2 ** 28


def affected_sets(ct: CompiledTask) -> tuple[np.ndarray, np.ndarray]:
    """Per switchable subtask (CSR rows), its switchable nodes and their ancestors reachable from the
    start, ascending: the nodes whose E its switch can change (what the incremental scorer
    re-evaluates; :func:`vaplan.planners.affected_sets` documents it)."""
    reach = np.zeros(ct.n_nodes, np.int8)
    K.reachable_any(ct.mode_auto, ct.mode_man, ct.mode_g0, ct.group_o0, ct.out_to, ct.start, reach)
    return K.affected_csr(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, reach,
                          len(ct.switchable))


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


class _Columns:
    """Every candidate's values at once, kept current as the plan grows (the dense scorer).

    Column ``j * copies + q`` of ``ST`` (N x K copies) holds the values of the plan with the candidate
    in slot ``j`` switched to autonomous, copy ``q`` with node 0 worth ``pin[q]`` (the cut graph's
    restart node; no copies without ``pin``). The first call fills every row (:func:`batch_rows`); a
    commit drops the winner's column and recomputes only the rows its switch can change: its nodes and
    their ancestors (:func:`affected_sets`). Every value is computed with the operations of a full
    evaluation of its plan, so the scores have the same bits as the naive reading of Alg. 3.1.
    """

    def __init__(self, ct: CompiledTask, ptr: np.ndarray, flat: np.ndarray, pin: np.ndarray):
        k = len(ct.switchable)
        self.ct, self.args, self.ptr, self.flat, self.pin = ct, ct.arrays, ptr, flat, pin
        self.copies = max(1, len(pin))
        self.ST = np.empty((ct.n_nodes, k * self.copies))
        self.acc, self.gt = np.empty(k * self.copies), np.empty(k * self.copies)
        self.colof = np.full(k, -1, np.int64)  # slot per candidate, -1 when not a column
        self.slot = np.empty(k, np.int64)  # candidate per slot
        self.R = 0
        self.plan: np.ndarray | None = None  # the plan the columns hold (None: not built)

    def _rows(self, rows: np.ndarray) -> None:
        K.batch_rows(self.args, self.plan, self.colof, self.R * self.copies, self.copies, self.pin, rows, self.ST,
                     self.acc, self.gt)

    def at_start(self, plan: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """``(len(cand), copies)``: E(start) per candidate and copy (built afresh unless the columns
        hold ``plan`` and every candidate)."""
        if self.plan is None or not np.array_equal(plan, self.plan) or (self.colof[cand] < 0).any():
            self.colof[:] = -1
            self.colof[cand] = np.arange(len(cand))
            self.slot[:len(cand)] = cand
            self.R = len(cand)
            self.plan = plan.copy()
            self._rows(np.arange(self.ct.n_nodes, dtype=np.int64))
        cols = self.colof[cand][:, None] * self.copies + np.arange(self.copies)
        return self.ST[self.ct.start][cols]

    def commit(self, plan: np.ndarray, s: int) -> tuple[np.ndarray, np.ndarray] | None:
        """``plan`` is the columns' plan with ``s`` switched: ``(values, rows)``, the plan's values per
        copy (N x copies) and the rows that changed; None when the columns did not hold ``s``
        (they are rebuilt on the next :meth:`at_start`)."""
        j = int(self.colof[s]) if self.plan is not None else -1
        if j < 0 or self.plan is None or self.plan[s] != 0 or plan[s] != 1 or \
                (np.flatnonzero(plan != self.plan) != s).any():
            self.plan = None
            return None
        c = self.copies
        values = self.ST[:, j * c:(j + 1) * c].copy()
        last = self.R - 1
        if j != last:
            self.ST[:, j * c:(j + 1) * c] = self.ST[:, last * c:(last + 1) * c]
            self.slot[j] = self.slot[last]
            self.colof[self.slot[j]] = j
        self.colof[s] = -1
        self.R = last
        self.plan = plan.copy()
        rows = self.flat[self.ptr[s]:self.ptr[s + 1]]
        if self.R:
            self._rows(rows)
        return values, rows


def _dense_fits(ct: CompiledTask, copies: int) -> bool:
    """Whether the dense scorer's columns (N x K x copies doubles) stay within :data:`DENSE_MAX_BYTES`."""
    return ct.n_nodes * len(ct.switchable) * copies * 8 <= DENSE_MAX_BYTES


class _AcyclicScorer(LadderScorer):
    """Candidate scores on a graph without loops, and the plan's values E and P (kept current by
    :meth:`commit` and :meth:`level`, the same bits as a full evaluation)."""

    def __init__(self, ct: CompiledTask, method: str, copies: int = 1):
        self.ct = ct
        self.method = method
        k = len(ct.switchable)
        self.args = ct.arrays
        self.E = np.empty(ct.n_nodes)
        K.evaluate(self.args, np.zeros(k, np.int8), self.E)
        self.P = np.empty(ct.n_nodes)
        self.p_next: np.ndarray | None = None  # the plan P is one update (at p_rows) away from
        self.p_rows: np.ndarray | None = None
        self.p_plan: np.ndarray | None = None  # the plan P holds
        self.dense = False
        if method == "incremental":
            # When the candidates' regions cover most of the graph (subtasks labelling nodes all over it),
            # scoring by region costs more than one sweep over every candidate at once. A region lies
            # between its subtask's first and last node in the evaluation order: when those spans
            # already cover most of the graph, the fast path's regions are not worth building.
            limit = DENSE_FRACTION * k * ct.n_nodes
            self.ptr, self.flat = affected_sets(ct)
            self.dense = k > 0 and _spans(ct) > limit and _dense_fits(ct, copies)
            if not self.dense:
                self.b_ptr, self.b_nodes, self.eligible = K.between_csr(
                    ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_o0, ct.out_to, self.ptr, self.flat, k)
                work = np.where(self.eligible == 1, np.diff(self.b_ptr), np.diff(self.ptr)).sum() if k else 0
                self.dense = bool(work > limit) and _dense_fits(ct, copies)
                self.scratch = self.E.copy()
                self.d = np.zeros(ct.n_nodes)
                self.dd = np.zeros(ct.n_nodes)
                self.inb = np.zeros(ct.n_nodes, np.int8)
            if self.dense and copies == 1:
                self.cols = _Columns(ct, self.ptr, self.flat, np.empty(0))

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
            out[:] = self.cols.at_start(plan, cand)[:, 0]
        else:  # the plain reading of Alg. 3.1: every candidate re-evaluated on the whole graph
            K.score_candidates_full(args, plan, cand, ct.start, np.empty(ct.n_nodes), out)
        return out

    def commit(self, plan: np.ndarray, s: int) -> None:
        rows = None
        if self.method == "incremental" and not self.dense:
            rows = self.flat[self.ptr[s]:self.ptr[s + 1]]
            K.evaluate_subset(self.args, plan, rows, self.E)
            self.scratch[:] = self.E
        elif self.method == "incremental" and (kept := self.cols.commit(plan, s)) is not None:
            values, rows = kept
            self.E[:] = values[:, 0]
        else:
            K.evaluate(self.args, plan, self.E)
        self._changed(plan, s, rows)

    def _changed(self, plan: np.ndarray, s: int, rows: np.ndarray | None) -> None:
        """Note that E changed at ``rows`` (None: anywhere) as ``s`` switched, for :meth:`level`'s P."""
        p = self.p_plan
        self.p_plan = self.p_next = self.p_rows = None
        if rows is not None and p is not None and p[s] == 0 and (np.flatnonzero(plan != p) == s).all():
            self.p_next, self.p_rows = plan.copy(), rows

    def level(self, plan: np.ndarray) -> tuple[float, float]:
        ct = self.ct
        if self.p_rows is not None and self.p_next is not None and np.array_equal(plan, self.p_next):
            K.success_nodes(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_const, ct.group_o0,
                            ct.out_to, ct.out_p, plan, self.p_rows, self.E, self.P)
        else:
            K.success(ct.mode_auto, ct.mode_man, ct.switch, ct.mode_g0, ct.group_const, ct.group_o0, ct.out_to,
                      ct.out_p, plan, self.E, self.P)
        self.p_plan, self.p_next, self.p_rows = plan.copy(), None, None
        return self.value, float(self.P[ct.start])


class _RestartScorer(LadderScorer):
    """Alg. 3.1 on a graph whose loops are restarts (and retries in place): the acyclic scorer runs on
    the cut graph with the restart node worth 0 and ``X``; per candidate ``f(0) = a``,
    ``f(X) = a + b X`` and ``E(start) = a / (1 - b)`` (``inf`` when ``b >= 1``: it never finishes).

    Dense, both values are two copies of one column set (one sweep), and a level costs the winner's
    ``a / (1 - b)`` and succeeds with ``P_cut / (1 - b)`` (``P_cut``: reaching a goal before a
    restart), as the online planner keeps it: equal to the loop solver's up to rounding; level 0 and
    a level within :data:`~vaplan.engine._cut.CUT_MARGIN` of never finishing take both from the loop
    solver. Else two region scorers, and every level from the loop solver."""

    def __init__(self, ct: CompiledTask, cut: CompiledTask, method: str):
        self.ct = ct
        scale = float(np.max(ct.mode_cost, initial=0.0) + np.max(ct.group_const, initial=0.0))
        self.X = 2.0 ** 20 * max(1.0, scale)
        self.s0 = _AcyclicScorer(cut, method, copies=2)
        self.cols: _Columns | None = None
        self.f1: tuple[np.ndarray, float] | None = None  # (plan, f(X) at the start) of the last commit
        if self.s0.dense:
            self.cols = _Columns(cut, self.s0.ptr, self.s0.flat, np.array([0.0, self.X]))
        else:
            cut_x = dataclasses.replace(cut, mode_cost=cut.mode_cost.copy())
            cut_x.mode_cost[-1] = self.X
            self.s1 = _AcyclicScorer(cut_x, method)

    def _closed(self, a, f1):
        with np.errstate(invalid="ignore", divide="ignore"):
            b = (f1 - a) / self.X
            return np.where(np.isfinite(a) & (b < 1.0), a / (1.0 - b), np.inf), b

    def scores(self, plan: np.ndarray, cand: np.ndarray) -> np.ndarray:
        if self.cols is not None:
            v = self.cols.at_start(plan, cand)
            a, f1 = v[:, 0], v[:, 1]
        else:
            a, f1 = self.s0.scores(plan, cand), self.s1.scores(plan, cand)
        return self._closed(a, f1)[0]

    def commit(self, plan: np.ndarray, s: int) -> None:
        if self.cols is None:
            self.s0.commit(plan, s)
            self.s1.commit(plan, s)
            return
        kept = self.cols.commit(plan, s)
        s0 = self.s0
        if kept is None:
            K.evaluate(s0.args, plan, s0.E)
            s0._changed(plan, s, None)
            self.f1 = None
            return
        values, rows = kept
        s0.E[:] = values[:, 0]
        s0._changed(plan, s, rows)
        self.f1 = (plan.copy(), float(values[s0.ct.start, 1]))

    def level(self, plan: np.ndarray) -> tuple[float, float]:
        if self.cols is None:
            return _exact_level(self.ct, plan)
        a, pa = self.s0.level(plan)  # the cut graph's E and P at the start, the restart node worth 0
        if self.f1 is None or not np.array_equal(plan, self.f1[0]):
            return _exact_level(self.ct, plan)
        e, b = self._closed(np.float64(a), np.float64(self.f1[1]))
        if not np.isfinite(e) or not 1.0 - b >= CUT_MARGIN:
            return _exact_level(self.ct, plan)
        return float(e), float(pa / (1.0 - b))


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
