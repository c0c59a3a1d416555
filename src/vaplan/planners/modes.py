"""Planning over several modes per subtask: the generalised VAP+ ladder and the global optimum over
the product of the modes (docs/planners.md, "More than two modes").

- **Ladder.** Level 0 runs every subtask with a choice at its lowest-degree mode (the first declared
  among equal degrees). Each step moves one subtask to a mode of strictly higher degree: the
  ``(subtask, mode)`` pair whose plan has the lowest E(start), the first in (subtask, mode)
  declaration order unless a later one is lower beyond the tie rule. It ends when no subtask can go
  higher. On a file with only ``autonomous`` and ``manual`` it is Alg. 3.1's ladder, number for
  number. On a graph without loops every candidate pair of a level is scored at once, with the
  bits of a full evaluation of its plan: afresh in cache-sized blocks of columns
  (:class:`~vaplan.engine._modes.PairBlocks`) when a step changes most rows
  (:data:`BLOCK_FRACTION`), else from columns kept across levels
  (:class:`~vaplan.engine._modes.PairColumns`). With loops (and ``method="naive"``) by the engine's
  ladder scorer (:func:`vaplan.engine.kernels.ladder_scorer`), one scorer per rank of candidate
  mode: the compiled task whose manual modes are the current plan and whose autonomous modes are
  each subtask's r-th higher mode.
- **Optimum.** ``exhaustive`` evaluates every plan of the product of the subtasks' choices;
  ``branch_and_bound`` (graphs without loops) decides subtasks in declaration order, bounding each
  subtree by the per-node relaxation (every node of an undecided subtask takes the cheapest of the
  modes it may still run, a lower bound because it optimises over a superset of the plans), warm
  started by the ladder's best level. ``auto`` picks ``exhaustive`` up to
  :data:`EXHAUSTIVE_MAX_PLANS` plans, else ``branch_and_bound``.
"""

from __future__ import annotations

import itertools

import numpy as np

from vaplan.engine import kernels as K
from vaplan.engine import ties
from vaplan.engine._modes import ModesCompiled, PairBlocks, PairColumns, compile_modes
from vaplan.errors import PlanError
from vaplan.model import Task, plan_autonomous

__all__ = ["mode_ladder", "mode_optimum", "ladder_of", "optimum_of", "EXHAUSTIVE_MAX_PLANS", "MODE_METHODS"]

#: ``mode_optimum(method="auto")`` evaluates every plan up to this many, else branches and bounds;
#: ``exhaustive`` refuses more than :data:`EXHAUSTIVE_LIMIT`.
EXHAUSTIVE_MAX_PLANS = 4096
EXHAUSTIVE_LIMIT = 1 << 20
MODE_METHODS = ("auto", "exhaustive", "branch_and_bound")


def _lowest_choice(mc: ModesCompiled) -> np.ndarray:
    """Per subtask, its lowest-degree choice (the first declared among equal degrees)."""
    out = np.empty(mc.k, np.int64)
    for s in range(mc.k):
        js = np.flatnonzero(mc.offers[s])
        out[s] = js[np.argmin(mc.degree[js])]  # argmin: the first of the lowest
    return out


def _first_lowest(values) -> int:
    best = 0
    for c in range(1, len(values)):
        if values[c] < values[best] and not ties(values[c], values[best]):
            best = c
    return best


def mode_ladder(task: Task, *, method: str = "incremental"):
    """The generalised VAP+ ladder (module docstring) as a list of :class:`~vaplan.planners.Level`.

    Parameters
    ----------
    task : Task
        The task (any modes).
    method : {"incremental", "naive"}, default "incremental"
        How the engine's scorer scores candidates (:func:`vaplan.levels`).

    Returns
    -------
    list of Level
        Level 0 (every subtask at its lowest-degree choice) to the last (none can go higher); each
        level's ``modes`` is its plan, ``switched`` the subtask moved and ``mode`` where to.

    Examples
    --------
    >>> from vaplan.planners.modes import mode_ladder
    >>> from vaplan.testing import toy_task
    >>> [lv.switched for lv in mode_ladder(toy_task())]
    [None, 'locate', 'grasp']
    """
    return ladder_of(task, compile_modes(task), method)


def ladder_of(task: Task, mc: ModesCompiled, method: str = "incremental"):
    """:func:`mode_ladder` on ``task``'s modes laid out as ``mc`` (e.g. with other numbers: the
    online planner's patched arrays); ``task`` names the subtasks and modes."""
    from vaplan.planners.vapplus import Level

    cur = _lowest_choice(mc)

    def level(lv: int, s: str | None, mode: str | None, e: float, p: float) -> Level:
        plan = mc.plan_of(cur)
        return Level(lv, s, plan_autonomous(task, plan), e, p, modes=plan, mode=mode)

    out: list[Level] = []
    cols = _pair_scorer(mc, cur) if method == "incremental" and not mc.base.cyclic else None
    if cols is not None:
        out.append(level(0, None, None, *cols.level()))
        while cols.R:
            subs, modes, vals = cols.scores()
            b = _first_lowest(vals)
            s, j = int(subs[b]), int(modes[b])
            cols.commit(s, j)
            cur[s] = j
            out.append(level(len(out), mc.subtasks[s], mc.modes[j], *cols.level()))
        return out
    while True:
        higher = [[j for j in np.flatnonzero(mc.offers[s]) if mc.degree[j] > mc.degree[cur[s]]]
                  for s in range(mc.k)]
        ranks = max((len(h) for h in higher), default=0)
        if ranks == 0:
            break
        scored: list[tuple[int, int, float, int]] = []
        scorers = []
        for r in range(ranks):
            alt = cur.copy()
            cand = [s for s in range(mc.k) if len(higher[s]) > r]
            for s in cand:
                alt[s] = higher[s][r]
            # the scorer over this rank's candidates only (switchable = cand, in order)
            sc = K.ladder_scorer(mc.compiled(cur, alt, np.asarray(cand, np.int64)), method)
            scorers.append((sc, cand))
            none = np.zeros(len(cand), np.int8)
            if not out:  # level 0, as the scorer of its plan values it (Alg. 3.1's level values)
                out.append(level(0, None, None, *sc.level(none.copy())))
            vals = sc.scores(none, np.arange(len(cand), dtype=np.int64))
            scored.extend((s, int(alt[s]), float(v), r) for s, v in zip(cand, vals, strict=True))
        scored.sort(key=lambda t: (t[0], t[1]))
        s, j, _, r = scored[_first_lowest([t[2] for t in scored])]
        sc, cand = scorers[r]
        plan = np.zeros(len(cand), np.int8)
        c = cand.index(s)
        plan[c] = 1
        sc.commit(plan, c)
        cur[s] = j
        out.append(level(len(out), mc.subtasks[s], mc.modes[j], *sc.level(plan)))
    if not out:
        out.append(level(0, None, None, *mc.evaluate(cur)))
    return out


#: The generalised ladder scores its candidates afresh in cache-sized blocks (:class:`PairBlocks`)
#: when a step changes on average more than this fraction of the rows some mode reaches, else keeps
#: every candidate's column (:class:`PairColumns`, when it fits).
BLOCK_FRACTION = 0.3


def _pair_scorer(mc: ModesCompiled, cur: np.ndarray) -> PairBlocks | PairColumns | None:
    """The candidates' scorer on a graph without loops: :class:`PairBlocks` when a subtask's move
    changes most rows (its nodes' ancestors, averaged over the subtasks), else :class:`PairColumns`
    when its columns fit, else None (one engine scorer per rank, built at every level)."""
    from vaplan.engine._modes import _changed_rows, _union_reach

    b = mc.base
    n = b.n_nodes
    lo = np.where(mc.table[:, 0] >= 0, mc.table.min(axis=1), -1).astype(np.int64)
    hi = np.where(mc.table[:, 0] >= 0, mc.table.max(axis=1), -1).astype(np.int64)
    reach = np.zeros(n, np.int8)
    _union_reach(lo, hi, b.mode_g0, b.group_o0, b.out_to, b.start, reach)
    reached = max(int(reach.sum()), 1)
    mark = np.zeros(n, np.int8)
    changed = np.zeros(n, np.int8)
    total = 0
    for s in range(mc.k):
        changed[:] = 0
        changed[mc.node_sub == s] = 1
        total += len(_changed_rows(lo, hi, b.mode_g0, b.group_o0, b.out_to, reach, changed, mark))
    if mc.k and total > BLOCK_FRACTION * mc.k * reached:
        return PairBlocks(mc, cur)
    return PairColumns(mc, cur) if PairColumns.fits(mc) else None


def _relaxed(mc: ModesCompiled, allowed: list[np.ndarray]) -> float:
    """E(start) of the per-node relaxation: each node takes the cheapest flat mode among those it
    runs under the modes ``allowed[s]`` still open to its subtask (graphs without loops)."""
    ct = mc.base
    E = np.zeros(ct.n_nodes)
    for i in range(ct.n_nodes):
        row = mc.table[i]
        if row[0] < 0:
            continue
        s = mc.node_sub[i]
        flats = set(row.tolist()) if s < 0 else {int(row[j]) for j in allowed[s]}
        best = np.inf
        for m in flats:
            g_best = np.inf
            for g in range(ct.mode_g0[m], ct.mode_g0[m + 1]):
                o0, o1 = ct.group_o0[g], ct.group_o0[g + 1]
                v = ct.group_const[g] + float(np.dot(ct.out_p[o0:o1], E[ct.out_to[o0:o1]]))
                g_best = min(g_best, v)
            best = min(best, ct.mode_cost[m] + g_best)
        E[i] = best
    return float(E[ct.start])


def mode_optimum(task: Task, method: str = "auto") -> dict:
    """The global optimum over the product of the subtasks' choices (module docstring).

    Parameters
    ----------
    task : Task
        The task.
    method : {"auto", "exhaustive", "branch_and_bound"}, default "auto"
        See the module docstring; ``branch_and_bound`` needs a graph without loops.

    Returns
    -------
    dict
        ``modes`` (the plan), ``expected_cost``, ``success_probability``, ``method`` (what ran) and
        ``nodes_explored`` (plans or search nodes evaluated). Among plans tying the optimum, the
        first in the product order (subtasks in declaration order, each from its lowest degree up)
        for ``exhaustive``.
    """
    return optimum_of(task, compile_modes(task), method)


def optimum_of(task: Task, mc: ModesCompiled, method: str = "auto") -> dict:
    """:func:`mode_optimum` on ``task``'s modes laid out as ``mc`` (see :func:`ladder_of`)."""
    if method not in MODE_METHODS:
        raise PlanError(f"unknown optimum method {method!r} for a task with several modes; "
                        f"choose from {', '.join(map(repr, MODE_METHODS))}")
    order = [sorted(np.flatnonzero(mc.offers[s]).tolist(), key=lambda j: (mc.degree[j], j)) for s in range(mc.k)]
    n_plans = int(np.prod([len(o) for o in order])) if order else 1
    if method == "auto":
        method = "exhaustive" if n_plans <= EXHAUSTIVE_MAX_PLANS or mc.base.cyclic else "branch_and_bound"
    if method == "exhaustive":
        if n_plans > EXHAUSTIVE_LIMIT:
            raise PlanError(f"method 'exhaustive' would evaluate {n_plans} plans; it is limited to {EXHAUSTIVE_LIMIT}")
        best, best_plan = np.inf, None
        for combo in itertools.product(*order):
            idx = np.asarray(combo, np.int64)
            v = mc.evaluate(idx, success=False)[0]
            if best_plan is None or (v < best and not ties(v, best)):
                best, best_plan = v, idx
        explored = n_plans
    else:
        if mc.base.cyclic:
            raise PlanError("method 'branch_and_bound' over several modes needs a graph without loops; use 'exhaustive'")
        best_plan, explored = _branch_and_bound(task, mc, order)
    assert best_plan is not None
    e, p = mc.evaluate(best_plan)
    plan = mc.plan_of(best_plan)
    return {"modes": plan, "autonomous": plan_autonomous(task, plan), "expected_cost": e,
            "success_probability": p, "method": method, "nodes_explored": explored}


def _branch_and_bound(task: Task, mc: ModesCompiled, order: list[list[int]]) -> tuple[np.ndarray, int]:
    ladder = ladder_of(task, mc)
    start = min(ladder, key=lambda lv: lv.expected_cost)
    best_plan = mc.plan_index(start.modes)
    best = mc.evaluate(best_plan, success=False)[0]
    explored = 0
    stack: list[list[int]] = [[]]
    while stack:
        fixed = stack.pop()
        explored += 1
        d = len(fixed)
        allowed = [np.asarray([fixed[s]]) if s < d else np.asarray(order[s]) for s in range(mc.k)]
        if d == mc.k:
            idx = np.asarray(fixed, np.int64)
            v = mc.evaluate(idx, success=False)[0]
            if v < best and not ties(v, best):
                best, best_plan = v, idx
            continue
        bound = _relaxed(mc, allowed)
        if bound == np.inf or bound > best or ties(bound, best):
            continue
        for j in reversed(order[d]):  # pushed last is explored first: the lowest degree first
            stack.append([*fixed, j])
    return best_plan, explored

