"""Uncertainty propagation: sample module parameters from their posteriors, evaluate vectorised.

Posteriors (from the annotations a fitting tool writes, see the core format):

- outcome probabilities of a group: a Dirichlet over (outcome 1, ..., outcome m, failure) with mean
  the point values ``p`` (failure = ``1 - sum p``) and concentration ``n_eff``:
  ``n_eff`` from the outcomes' ``p_ci`` by moment matching a Beta to each interval (a 95 % interval
  of width ``w`` has ``sd = w / 3.92``; ``n_eff = p (1 - p) / sd^2 - 1``; the median over the group's
  outcomes), else from the execution count ``n`` of the group or mode (``n_eff = n + 1``, Jeffreys
  0.5 per category ... as ``alpha_i = n p_i + 0.5``), else fixed. Sampling from a Dirichlet keeps
  every group's sum <= 1 (the failure mass absorbs the rest).
- costs (mode ``cost`` with ``cost_ci``, outcome ``cost`` with ``cost_ci``, ``failure_cost`` with
  ``failure_cost_ci``): a Gamma with mean the point value and ``sd = width / 3.92``; fixed without an
  interval.

Every sample is evaluated by a compiled kernel over all nodes (parallel over samples).

Tasks with loops (a cycle or a ``failure_to``): each sample is solved exactly as a stochastic
shortest-path problem (:mod:`vaplan.analysis._loops`: policy iteration, dense solves), per level
plan and for the relaxed optimum. A sample in which a plan never finishes gives it E = +inf; the
bands are then the quantiles of the extended numbers (an infinite quantile is JSON ``null``),
``p_finishes`` is the share of samples in which the level's plan finishes with probability 1 and a
sample in which no level finishes counts for no level (``p_level_optimal`` sums to less than 1).
Every result carries the success probability P(reach a goal) of each level's plan per sample, with
its bands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan._checks import check_int
from vaplan.analysis import _loops
from vaplan.engine import compile_task
from vaplan.engine import kernels as AK
from vaplan.model import AUTONOMOUS, MANUAL, Task
from vaplan.planners import levels as _levels
from vaplan.planners import optimum as _optimum
from vaplan.planners.optimum import repeated_subtasks

__all__ = ["UncertaintyResult", "sample_arrays", "uncertainty"]

Z95 = 3.92


def _gamma(rng, mean: float, ci, n: int) -> np.ndarray:
    if ci is None or mean <= 0:
        return np.full(n, mean)
    sd = (float(ci[1]) - float(ci[0])) / Z95
    if sd <= 0:
        return np.full(n, mean)
    shape = (mean / sd) ** 2
    return rng.gamma(shape, sd * sd / mean, n)


def sample_arrays(task: Task, n: int, *, seed: int = 0):
    """``n`` posterior samples of the compiled arrays: (mode_cost, out_p, out_cost, group_fail),
    each of shape (n, ...), in :func:`vaplan.engine.compile_task` order (a group with
    ``failure_to`` has its failure transition as the last outcome column: p = the sampled failure
    mass, cost 0)."""
    return _draw(task, compile_task(task).ids, n, seed)


def _draw(task: Task, ids, n: int, seed: int):
    """:func:`sample_arrays` over the nodes in ``ids`` order."""
    rng = np.random.default_rng(seed)
    mode_cost, out_p, out_cost, group_fail = [], [], [], []
    for nid in ids:
        node = task.nodes[nid]
        if node.kind == "goal":
            continue
        names = [AUTONOMOUS, MANUAL] if node.switchable else [next(iter(node.modes))]
        for name in names:
            mode = node.modes[name]
            mode_cost.append(_gamma(rng, mode.cost, mode.annotations.get("cost_ci"), n))
            for g in mode.groups:
                ps = np.array([o.p for o in g.outcomes])
                fail = max(0.0, 1.0 - ps.sum())
                neffs = []
                for o in g.outcomes:
                    ci = o.annotations.get("p_ci")
                    if ci is not None and 0 < o.p < 1:
                        sd = (float(ci[1]) - float(ci[0])) / Z95
                        if sd > 0:
                            neffs.append(o.p * (1 - o.p) / sd**2 - 1)
                count = g.annotations.get("n", mode.annotations.get("n"))
                alpha = None
                if neffs:
                    alpha = np.append(ps, fail) * max(float(np.median(neffs)), 1e-3)
                elif count:
                    alpha = np.append(ps, fail) * float(count) + 0.5
                if alpha is None:
                    block = np.tile(ps, (n, 1))
                else:
                    if fail == 0.0:
                        alpha = alpha[:-1]
                    alpha = np.maximum(alpha, 1e-6)
                    draw = rng.dirichlet(alpha, n)
                    block = draw[:, : len(ps)]
                back = getattr(g, "failure_to", None) is not None
                if back:  # the compiled layout's failure transition: its p is the failure mass
                    block = np.column_stack([block, np.maximum(0.0, 1.0 - block.sum(axis=1))])
                out_p.append(block)
                for o in g.outcomes:
                    out_cost.append(_gamma(rng, o.cost, o.annotations.get("cost_ci"), n))
                if back:
                    out_cost.append(np.zeros(n))
                group_fail.append(_gamma(rng, g.failure_cost, g.annotations.get("failure_cost_ci"), n))
    stack = lambda xs: np.ascontiguousarray(np.column_stack(xs)) if xs else np.zeros((n, 0))  # noqa: E731
    return (stack(mode_cost), np.ascontiguousarray(np.hstack(out_p)) if out_p else np.zeros((n, 0)),
            stack(out_cost), stack(group_fail))


@dataclass(frozen=True)
class UncertaintyResult:
    """Monte Carlo summary. ``level_costs``: (samples, K+1) E(start) of each point-estimate level's
    plan; ``bands``: per level (2.5 %, 50 %, 97.5 %) quantiles; ``p_level_optimal``: the share of
    samples in which that level's plan is the cheapest of the ladder; ``p_plan_optimal``: exact
    optimum plan -> share of samples (None when subtasks label several nodes); ``expected_regret``:
    mean of E(point-estimate optimum) - E(sample optimum)."""

    samples: int
    levels: tuple[tuple[str, ...], ...]
    bands: np.ndarray
    p_level_optimal: np.ndarray
    p_plan_optimal: dict | None
    expected_regret: float | None
    level_costs: np.ndarray
    level_success: np.ndarray | None = None
    finishes: np.ndarray | None = None  # p_finishes, kept when the samples are not (summary only)

    @property
    def success_bands(self) -> np.ndarray | None:
        """Per level (2.5 %, 50 %, 97.5 %) quantiles of the plan's success probability."""
        if self.level_success is None:
            return None
        return np.quantile(self.level_success, [0.025, 0.5, 0.975], axis=0).T

    @property
    def p_finishes(self) -> np.ndarray:
        """Per level: the share of samples in which its plan finishes with probability 1."""
        if self.finishes is not None:
            return self.finishes
        return np.isfinite(self.level_costs).mean(axis=0)

    def to_dict(self) -> dict:
        """The JSON of ``vaplan uncertainty --json``: ``samples``, ``levels`` (per level its
        ``autonomous`` plan, the ``low``/``median``/``high`` 95 % band of E(start), ``p_optimal``,
        ``p_finishes`` and the success-probability band), ``p_plan_optimal`` and
        ``expected_regret``; infinite quantiles are ``null``."""
        sb = self.success_bands
        fin = self.p_finishes
        levels = []
        for L, (a, b, p) in enumerate(zip(self.levels, self.bands, self.p_level_optimal, strict=True)):
            row = {"level": L, "autonomous": list(a), "low": _num(b[0]), "median": _num(b[1]), "high": _num(b[2]),
                   "p_optimal": float(p), "p_finishes": float(fin[L])}
            row["success_probability"] = None if sb is None else {
                "low": float(sb[L, 0]), "median": float(sb[L, 1]), "high": float(sb[L, 2])}
            levels.append(row)
        return {
            "samples": self.samples,
            "levels": levels,
            "plans": None if self.p_plan_optimal is None else [
                {"autonomous": list(k), "p_optimal": v} for k, v in self.p_plan_optimal.items()],
            "expected_regret": None if self.expected_regret is None else _num(self.expected_regret),
        }


def uncertainty(task: Task, *, samples: int = 1000, seed: int = 0, chunk: int = 2000) -> UncertaintyResult:
    """Propagate parameter posteriors (module docstring) through the ladder and the optimum.

    Parameters
    ----------
    task : Task
        A fitted task (its ``n`` annotations set the posteriors; an unfitted file gets vague ones).
    samples : int, default 1000
        Posterior samples.
    seed : int, default 0
        Seed of the sampling (results are identical for a seed).
    chunk : int, default 2000
        Samples evaluated per batch (memory).

    Returns
    -------
    UncertaintyResult
        Bands of every level's E(start) and success probability, P(level optimal), P(plan
        optimal) and the expected regret.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> from vaplan.analysis import uncertainty
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> res = uncertainty(task, samples=200)
    >>> bool(abs(res.p_level_optimal.sum() - 1) < 1e-9)
    True
    """
    samples = check_int(samples, "samples", low=1)
    chunk = check_int(chunk, "chunk", low=1)
    if _loops.has_loops(task):
        return _uncertainty_loops(task, samples=samples, seed=seed, chunk=chunk)
    ct = compile_task(task)
    lv = _levels(task)
    k = len(ct.switchable)
    plans = np.zeros((len(lv.levels) + 1, k), np.int8)
    for i, level in enumerate(lv.levels):
        plans[i] = ct.plan_vector(level.autonomous)
    best = _optimum(task)
    plans[-1] = ct.plan_vector(best.autonomous)
    decomposable = not repeated_subtasks(ct)
    costs, relaxed, choices = [], [], []
    done = 0
    sub = 0
    while done < samples:
        m = min(chunk, samples - done)
        mc, op, oc, gf = sample_arrays(task, m, seed=seed * 1_000_003 + sub)
        gc = np.empty((m, len(ct.group_const)))
        AK.group_constants(op, oc, gf, ct.group_o0, gc)
        out = np.empty((m, plans.shape[0]))
        rel = np.empty(m)
        ch = np.zeros((m, k), np.int8)
        AK.sample_costs(ct.mode_auto, ct.mode_man, ct.switch, mc, ct.mode_g0, gc, ct.group_o0, ct.out_to, op,
                        plans, ct.start, ct.n_nodes, out, rel, ch)
        costs.append(out)
        relaxed.append(rel)
        choices.append(ch)
        done += m
        sub += 1
    C = np.vstack(costs)
    level_costs = C[:, :-1]
    # ties go to the highest level, as vaplan.levels' optimal_level
    winners = level_costs.shape[1] - 1 - np.argmin(level_costs[:, ::-1], axis=1)
    p_level = np.bincount(winners, minlength=level_costs.shape[1]) / samples
    bands = np.quantile(level_costs, [0.025, 0.5, 0.975], axis=0).T
    p_plan = regret = None
    if decomposable:
        R = np.concatenate(relaxed)
        CH = np.vstack(choices)
        keys, counts = np.unique(CH, axis=0, return_counts=True)
        p_plan = {tuple(s for s, on in zip(ct.switchable, key, strict=True) if on): float(c) / samples
                  for key, c in sorted(zip(keys.tolist(), counts, strict=True), key=lambda kc: -kc[1])}
        regret = float(np.mean(C[:, -1] - R))
    success = _acyclic_success(task, ct, plans[:-1], seed, samples, chunk)
    return UncertaintyResult(samples, tuple(level.autonomous for level in lv.levels), bands, p_level, p_plan,
                             regret, level_costs, success)


#: Above this many nodes the acyclic path skips the success-probability bands (a Python pass).
SUCCESS_MAX_NODES = 5000


def _num(x) -> float | None:
    x = float(x)
    return None if math.isinf(x) or math.isnan(x) else x


def _acyclic_success(task: Task, ct, plans: np.ndarray, seed: int, samples: int, chunk: int) -> np.ndarray | None:
    """P(goal) of each plan per sample on an acyclic task (the same samples as the costs): one pass
    in evaluation order, vectorised over samples, each node taking the group the kernel takes (the
    first cheapest). ``None`` above :data:`SUCCESS_MAX_NODES` nodes."""
    if ct.n_nodes > SUCCESS_MAX_NODES:
        return None
    out = []
    done = sub = 0
    goal = np.array([task.nodes[nid].kind == "goal" for nid in ct.ids])
    while done < samples:
        m = min(chunk, samples - done)
        mc, op, oc, gf = sample_arrays(task, m, seed=seed * 1_000_003 + sub)
        gc = np.empty((m, len(ct.group_const)))
        AK.group_constants(op, oc, gf, ct.group_o0, gc)
        res = np.empty((m, plans.shape[0]))
        for j, plan in enumerate(plans):
            E = np.zeros((ct.n_nodes, m))
            S = np.zeros((ct.n_nodes, m))
            for i in range(ct.n_nodes):
                if goal[i]:
                    S[i] = 1.0
                    continue
                sw = ct.switch[i]
                md = ct.mode_auto[i] if (sw >= 0 and plan[sw] == 1) else ct.mode_man[i]
                best = None
                for g in range(ct.mode_g0[md], ct.mode_g0[md + 1]):
                    v = gc[:, g].copy()
                    sp = np.zeros(m)
                    for o in range(ct.group_o0[g], ct.group_o0[g + 1]):
                        v += op[:, o] * E[ct.out_to[o]]
                        sp += op[:, o] * S[ct.out_to[o]]
                    if best is None:
                        best, bs = v, sp
                    else:
                        take = v < best
                        best = np.where(take, v, best)
                        bs = np.where(take, sp, bs)
                E[i] = mc[:, md] + best
                S[i] = bs
            res[:, j] = S[ct.start]
        out.append(res)
        done += m
        sub += 1
    return np.clip(np.vstack(out), 0.0, 1.0)


def _quantiles(x: np.ndarray, qs) -> np.ndarray:
    """Column quantiles with NumPy's linear rule, exact on +inf (an infinite neighbour gives +inf)."""
    if np.all(np.isfinite(x)):
        return np.quantile(x, qs, axis=0).T
    xs = np.sort(x, axis=0)
    n = xs.shape[0]
    out = np.empty((x.shape[1], len(qs)))
    for j, q in enumerate(qs):
        h = (n - 1) * q
        lo = int(math.floor(h))
        hi = min(lo + 1, n - 1)
        w = h - lo
        a, b = xs[lo], xs[hi]
        fin = np.isfinite(a) & np.isfinite(b)
        diff = np.subtract(b, a, out=np.zeros_like(a), where=fin)
        out[:, j] = np.where(fin, a + w * diff, a if w == 0 else np.maximum(a, b))
    return out


def _uncertainty_loops(task: Task, *, samples: int, seed: int, chunk: int) -> UncertaintyResult:
    """:func:`uncertainty` on a task with loops (module docstring)."""
    lm = _loops.build(task)
    lv = _levels(task)
    k = len(lm.switchable)
    pos = {s: i for i, s in enumerate(lm.switchable)}

    def vec(auto):
        v = np.zeros(k, np.int8)
        for s in auto:
            if s in pos:
                v[pos[s]] = 1
        return v

    plans = [vec(level.autonomous) for level in lv.levels]
    best = _optimum(task)
    plans.append(vec(best.autonomous))
    per_subtask: dict[str, int] = {}
    for node in task.nodes.values():
        if node.switchable:
            per_subtask[node.subtask] = per_subtask.get(node.subtask, 0) + 1
    decomposable = all(c == 1 for c in per_subtask.values())
    ids = compile_task(task).ids  # the draws of sample_arrays, whatever the task
    rep = _loops.Repricer(task, lm, ids)
    C = np.empty((samples, len(plans)))
    S = np.empty((samples, len(plans)))
    R = np.empty(samples)
    CH = np.zeros((samples, k), np.int8)
    done = sub = 0
    while done < samples:
        m = min(chunk, samples - done)
        mc, op, oc, gf = _draw(task, ids, m, seed * 1_000_003 + sub)
        for r in range(m):
            lm_s = rep.model(mc[r], op[r], oc[r], gf[r])
            for j, plan in enumerate(plans):
                C[done + r, j], S[done + r, j] = _loops.plan_value(lm_s, plan)
            if decomposable:
                choice = _loops.best_plan(lm_s, False)
                R[done + r] = _loops.plan_value(lm_s, None)[0]
                if choice is not None:
                    CH[done + r] = choice
        done += m
        sub += 1
    level_costs = C[:, :-1]
    finite_any = np.isfinite(level_costs).any(axis=1)
    winners = level_costs.shape[1] - 1 - np.argmin(level_costs[:, ::-1], axis=1)
    p_level = np.bincount(winners[finite_any], minlength=level_costs.shape[1]) / samples
    bands = _quantiles(level_costs, [0.025, 0.5, 0.975])
    p_plan = regret = None
    if decomposable:
        ok = np.isfinite(R)
        keys, counts = np.unique(CH[ok], axis=0, return_counts=True) if ok.any() else (np.zeros((0, k)), [])
        p_plan = {tuple(s for s, on in zip(lm.switchable, key, strict=True) if on): float(c) / samples
                  for key, c in sorted(zip(np.asarray(keys).tolist(), counts, strict=True), key=lambda kc: -kc[1])}
        gaps = C[ok, -1] - R[ok]
        regret = float(np.mean(gaps)) if gaps.size else None
        if regret is not None and not math.isfinite(regret):
            regret = math.inf
    return UncertaintyResult(samples, tuple(level.autonomous for level in lv.levels), bands, p_level, p_plan,
                             regret, level_costs, S[:, :-1])
