"""Uncertainty propagation: sample module parameters from their posteriors, evaluate vectorised.

Posteriors (from the annotations a fitting tool writes, see the core format):

- outcome probabilities of a group: a Dirichlet over (outcome 1, ..., outcome m, failure), the
  first rule that applies (:func:`_group_alpha`): (1) the counts a fit writes (``n`` = k on each
  outcome, ``n`` executions on the group or mode): ``Dirichlet(1 + k_1, ..., 1 + k_m, 1 + n - sum
  k)``, the posterior under the uniform prior whose one-outcome marginal is the ``Beta(1 + k, 1 + n
  - k)`` of the fit's ``p_ci``; (2) the outcomes' ``p_ci`` alone: a Beta moment-matched to each
  interval (a 95 % interval of width ``w`` has ``sd = w / 3.92``; ``n_eff = m (1 - m) / sd^2 - 1``
  with ``m`` the point value when it lies strictly inside its interval, else the interval's
  midpoint; the median over the group's outcomes) around the means ``m``; (3) an execution count
  ``n`` alone: ``alpha_i = n p_i + 0.5`` per category, failure included; else fixed. A point value
  at the edge (a fitted ``p = 1``: every execution succeeded) is never sampled as certain when the
  data leave room for failure. Sampling from a Dirichlet keeps every group's sum <= 1 (the failure
  mass absorbs the rest).
- costs (mode ``cost`` with ``cost_ci``, outcome ``cost`` with ``cost_ci``, ``failure_cost`` with
  ``failure_cost_ci``): a Gamma with mean the point value and ``sd = width / 3.92``; fixed without an
  interval.

Every sample is evaluated by a compiled kernel over all nodes (parallel over samples).

Tasks with loops (a cycle or a ``failure_to``): each sample's arrays take the compiled task's place
and the engine's loop solver solves it exactly (a stochastic shortest-path problem), per level plan
and for the relaxed optimum. A sample in which a plan never finishes gives it E = +inf; the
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
from vaplan.analysis import _parametric
from vaplan.analysis._params import sampled_modes
from vaplan.engine import compile_task
from vaplan.engine import kernels as AK
from vaplan.model import Task
from vaplan.model._task import PROB_TOL, missing_mass
from vaplan.parallel import register_warmup
from vaplan.planners import levels as _levels
from vaplan.planners import optimum as _optimum
from vaplan.planners.optimum import repeated_subtasks

__all__ = ["UncertaintyResult", "sample_arrays", "uncertainty"]

Z95 = 3.92


def _group_alpha(g, mode) -> np.ndarray | None:
    """Dirichlet parameters of a group's outcome probabilities (its outcomes, then its failure when
    that category has mass), or ``None`` when nothing says how uncertain they are (module docstring).

    1. Counts (what ``vaplan fit`` writes: ``n`` = k on every outcome, ``n`` on the group or mode):
       ``Dirichlet(1 + k_1, ..., 1 + k_m, 1 + n - sum k)``, the uniform-prior posterior whose
       one-outcome marginal is the ``Beta(1 + k, 1 + n - k)`` of the fit's ``p_ci``;
    2. intervals (``p_ci``): a Beta moment-matched to each interval (``sd = width / 3.92``) around the
       point value when it lies strictly inside its interval, else around the interval's midpoint
       (a fitted ``p = 1`` with ``p_ci [0.63, 0.997]``: the interval, not the point, says where p
       lies); concentration the median over the group's outcomes;
    3. an execution count ``n`` alone: ``alpha = n p + 0.5`` per category (failure included).
    """
    ps = np.array([o.p for o in g.outcomes])
    count = g.annotations.get("n", mode.annotations.get("n"))
    outcome_counts = [o.annotations.get("n") for o in g.outcomes]
    if count and all(k is not None for k in outcome_counts):
        return np.array([1.0 + k for k in outcome_counts] + [1.0 + max(float(count) - sum(outcome_counts), 0.0)])
    neffs, means = [], []
    for o in g.outcomes:
        m, ci = o.p, o.annotations.get("p_ci")
        if ci is not None:
            lo, hi = float(ci[0]), float(ci[1])
            if not lo < m < hi:
                m = 0.5 * (lo + hi)
            sd = (hi - lo) / Z95
            if sd > 0 and 0 < m < 1:
                neffs.append(m * (1 - m) / sd**2 - 1)
        means.append(m)
    if neffs:
        mean = np.array(means)
        if mean.sum() > 1:
            mean = mean / mean.sum()
        a = np.append(mean, 1.0 - mean.sum()) * max(float(np.median(neffs)), 1e-3)
        return a if a[-1] > 0 else a[:-1]
    if count:
        return np.append(ps, max(0.0, 1.0 - ps.sum())) * float(count) + 0.5
    return None


def _gamma_params(mean: float, ci) -> tuple[float, float]:
    """(shape, scale) of the cost posterior, or (0, mean) for a fixed cost (no interval)."""
    if ci is None or mean <= 0:
        return 0.0, mean
    sd = (float(ci[1]) - float(ci[0])) / Z95
    if sd <= 0:
        return 0.0, mean
    return (mean / sd) ** 2, sd * sd / mean


@dataclass(frozen=True)
class _Posterior:
    """The posteriors of one task's compiled arrays, laid out for drawing every sample at once.

    Dirichlet groups draw one Gamma(alpha_c, 1) variate per category ``c`` (``alpha``; categories
    ``cat0[d]:cat0[d+1]`` belong to Dirichlet ``d``) and normalise; outcome column ``j`` takes
    category ``col_cat[j]`` (``-1``: the fixed ``col_p[j]``); a failure-transition column takes the
    failure mass ``1 - sum`` of its group's outcome columns (``fail_cols``, ``fail_g0``/``fail_g1``).
    Costs are Gamma(shape, scale) per entry (shape 0: the fixed value ``scale``)."""

    alpha: np.ndarray
    cat0: np.ndarray
    col_cat: np.ndarray
    col_p: np.ndarray
    fail_cols: np.ndarray
    fail_g0: np.ndarray
    fail_g1: np.ndarray
    mode_cost: tuple[np.ndarray, np.ndarray]
    out_cost: tuple[np.ndarray, np.ndarray]
    group_fail: tuple[np.ndarray, np.ndarray]
    owner: np.ndarray  # per category: its Dirichlet
    rand_cols: np.ndarray  # bool per outcome column: drawn (col_cat >= 0)

    @property
    def width(self) -> int:
        """Floats per sample in the widest drawn array."""
        return max(len(self.alpha), len(self.col_cat), len(self.mode_cost[0]), 1)


#: Bytes of the widest drawn array per batch of samples: the draws are a few passes over
#: (batch, parameters) arrays, faster per sample while those stay in the CPU's cache, and processes
#: drawing side by side then do not queue on the memory bus (measured in docs/analysis.md).
BATCH_BYTES = 4 << 20


def _posterior(task: Task, ids, every_mode: bool = False) -> _Posterior:
    """The task's :class:`_Posterior` over the nodes in ``ids`` order (kept with the task); with
    ``every_mode``, over every mode of every node in the node's own order (a task with modes of its
    own, laid out as :func:`vaplan.engine._modes.compile_modes` does)."""
    return task.cached(("posterior", tuple(ids), every_mode), lambda: _build_posterior(task, ids, every_mode))


def _every_mode(task: Task, ids):
    for nid in ids:
        node = task.nodes[nid]
        if node.kind != "goal":
            for name, mode in node.modes.items():
                yield nid, name, mode


def _build_posterior(task: Task, ids, every_mode: bool = False) -> _Posterior:
    alpha: list[float] = []
    cat0 = [0]
    col_cat: list[int] = []
    col_p: list[float] = []
    fail_cols: list[int] = []
    fail_g0: list[int] = []
    fail_g1: list[int] = []
    mc: list[tuple[float, float]] = []
    oc: list[tuple[float, float]] = []
    gf: list[tuple[float, float]] = []
    for _nid, _name, mode in (_every_mode(task, ids) if every_mode else sampled_modes(task, ids)):
        mc.append(_gamma_params(mode.cost, mode.annotations.get("cost_ci")))
        for g in mode.groups:
            ps = np.array([o.p for o in g.outcomes])
            fail = missing_mass(float(ps.sum()))
            a = _group_alpha(g, mode)
            first = len(col_cat)
            if a is None:
                col_cat.extend([-1] * len(ps))
            else:
                c0 = len(alpha)
                alpha.extend(np.maximum(a, 1e-6).tolist())
                cat0.append(len(alpha))
                col_cat.extend(range(c0, c0 + len(ps)))
            col_p.extend(ps.tolist())
            for o in g.outcomes:
                oc.append(_gamma_params(o.cost, o.annotations.get("cost_ci")))
            if getattr(g, "failure_to", None) is not None:  # the compiled failure transition
                fail_cols.append(len(col_cat))
                fail_g0.append(first)
                fail_g1.append(len(col_cat))
                col_cat.append(-1)
                col_p.append(fail)
                oc.append((0.0, 0.0))
            gf.append(_gamma_params(g.failure_cost, g.annotations.get("failure_cost_ci")))

    def pair(xs):
        arr = np.array(xs, dtype=float).reshape(-1, 2)
        return np.ascontiguousarray(arr[:, 0]), np.ascontiguousarray(arr[:, 1])

    cat0_a, col_cat_a = np.array(cat0, np.int64), np.array(col_cat, np.int64)
    return _Posterior(np.array(alpha), cat0_a, col_cat_a, np.array(col_p),
                      np.array(fail_cols, np.int64), np.array(fail_g0, np.int64), np.array(fail_g1, np.int64),
                      pair(mc), pair(oc), pair(gf), np.repeat(np.arange(len(cat0_a) - 1), np.diff(cat0_a)),
                      col_cat_a >= 0)


def _draw_costs(rng, params: tuple[np.ndarray, np.ndarray], n: int) -> np.ndarray:
    shape, scale = params
    out = np.empty((n, len(shape)))
    rand = shape > 0
    out[:, ~rand] = scale[~rand]
    if rand.any():
        out[:, rand] = rng.gamma(shape[rand], scale[rand], size=(n, int(rand.sum())))
    return out


def sample_arrays(task: Task, n: int, *, seed: int = 0):
    """``n`` posterior samples of the compiled arrays: (mode_cost, out_p, out_cost, group_fail),
    each of shape (n, ...), in :func:`vaplan.engine.compile_task` order (a group with
    ``failure_to`` has its failure transition as the last outcome column: p = the sampled failure
    mass, cost 0)."""
    return _draw(task, compile_task(task).ids, n, seed)


def _draw(task: Task, ids, n: int, seed: int, every_mode: bool = False):
    """:func:`sample_arrays` over the nodes in ``ids`` order: a Dirichlet per group as normalised
    Gamma variates, every sample of every array drawn in one call each (a sample whose Gamma
    variates all underflow to 0 keeps the point values)."""
    post = _posterior(task, ids, every_mode)
    rng = np.random.default_rng(seed)
    out_p = np.empty((n, len(post.col_cat)))
    out_p[:] = post.col_p
    if len(post.alpha):
        G = rng.standard_gamma(post.alpha, size=(n, len(post.alpha)))
        sums = np.add.reduceat(G, post.cat0[:-1], axis=1)
        denom = sums[:, post.owner]
        ok = denom > 0
        D = np.divide(G, denom, out=np.zeros_like(G), where=ok)
        rand = post.rand_cols
        cats = post.col_cat[rand]
        out_p[:, rand] = np.where(ok[:, cats], D[:, cats], post.col_p[rand])
    if len(post.fail_cols):
        csum = np.concatenate([np.zeros((n, 1)), np.cumsum(out_p, axis=1)], axis=1)
        miss = 1.0 - (csum[:, post.fail_g1] - csum[:, post.fail_g0])
        out_p[:, post.fail_cols] = np.where(miss > PROB_TOL, miss, 0.0)
    return (_draw_costs(rng, post.mode_cost, n), out_p, _draw_costs(rng, post.out_cost, n),
            _draw_costs(rng, post.group_fail, n))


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
    success_summary: np.ndarray | None = None  # success_bands, kept when the samples are not
    level_modes: tuple[dict, ...] | None = None  # each level's modes plan (a task with modes of its own)
    autonomous_of: object = None  # a modes plan -> its autonomous subtasks (p_plan_optimal's keys are modes plans)

    @property
    def success_bands(self) -> np.ndarray | None:
        """Per level (2.5 %, 50 %, 97.5 %) quantiles of the plan's success probability."""
        bands = self.success_summary if self.level_success is None else np.quantile(
            self.level_success, [0.025, 0.5, 0.975], axis=0).T
        return None if bands is None else np.clip(bands, 0.0, 1.0)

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
            if self.level_modes is not None:
                row["modes"] = dict(self.level_modes[L])
            levels.append(row)
        if self.p_plan_optimal is None:
            plans = None
        elif self.level_modes is not None:
            auto = self.autonomous_of
            assert callable(auto)
            plans = [{"autonomous": list(auto(k)), "modes": dict(k), "p_optimal": v} for k, v in self.p_plan_optimal.items()]
        else:
            plans = [{"autonomous": list(k), "p_optimal": v} for k, v in self.p_plan_optimal.items()]
        return {
            "samples": self.samples,
            "levels": levels,
            "plans": plans,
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
        Samples evaluated per batch at most (memory). On large tasks a batch is smaller, so that
        its widest drawn array stays near :data:`BATCH_BYTES` and in the CPU's cache.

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
    if task.multimode:
        from vaplan.analysis.uncertainty_modes import uncertainty_modes

        return uncertainty_modes(task, samples=samples, seed=seed, chunk=chunk)
    if _parametric.needs_loop_analysis(task):
        return _uncertainty_loops(task, samples=samples, seed=seed, chunk=chunk)
    compiled = compile_task(task)
    lv, plans = _point_plans(task, compiled)
    k = len(compiled.switchable)
    decomposable = not repeated_subtasks(compiled)
    costs, relaxed, choices, succ = [], [], [], []
    done = 0
    sub = 0
    chunk = max(1, min(chunk, BATCH_BYTES // (8 * _posterior(task, compiled.ids).width)))
    while done < samples:
        m = min(chunk, samples - done)
        mc, op, oc, gf = _draw(task, compiled.ids, m, seed * 1_000_003 + sub)
        gc = np.empty((m, len(compiled.group_const)))
        AK.group_constants(op, oc, gf, compiled.group_o0, compiled.fail_out, gc)
        out = np.empty((m, plans.shape[0]))
        rel = np.empty(m)
        ch = np.zeros((m, k), np.int8)
        sp = np.empty((m, plans.shape[0]))
        AK.sample_costs(compiled.arrays._replace(mode_cost=mc, group_const=gc, out_p=op), plans, compiled.start, compiled.n_nodes,
                        out, rel, ch, sp)
        costs.append(out)
        succ.append(sp[:, :-1])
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
        p_plan = {tuple(s for s, on in zip(compiled.switchable, key, strict=True) if on): float(c) / samples
                  for key, c in sorted(zip(keys.tolist(), counts, strict=True), key=lambda kc: -kc[1])}
        regret = float(np.mean(C[:, -1] - R))
    return UncertaintyResult(samples, tuple(level.autonomous for level in lv.levels), bands, p_level, p_plan,
                             regret, level_costs, np.vstack(succ))


def _point_plans(task: Task, compiled):
    """The point-estimate ladder and its plan vectors, the exact optimum's plan last (cached on the
    immutable task: a sweep calls :func:`uncertainty` once per chunk on the same task)."""
    def compute():
        lv = _levels(task)
        plans = np.zeros((len(lv.levels) + 1, len(compiled.switchable)), np.int8)
        for i, level in enumerate(lv.levels):
            plans[i] = compiled.plan_vector(level.autonomous)
        plans[-1] = compiled.plan_vector(_optimum(task).autonomous)
        return lv, plans

    return task.cached("uncertainty_plans", compute)


def _num(x) -> float | None:
    x = float(x)
    return None if math.isinf(x) or math.isnan(x) else x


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


def _level_stats(level_costs: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """P(level optimal) (ties to the highest level; a sample in which no level finishes counts for
    none) and the 2.5/50/97.5 % bands (exact on +inf) of per-sample level costs."""
    finite_any = np.isfinite(level_costs).any(axis=1)
    winners = level_costs.shape[1] - 1 - np.argmin(level_costs[:, ::-1], axis=1)
    p_level = np.bincount(winners[finite_any], minlength=level_costs.shape[1]) / samples
    return p_level, _quantiles(level_costs, [0.025, 0.5, 0.975])


def _uncertainty_loops(task: Task, *, samples: int, seed: int, chunk: int) -> UncertaintyResult:
    """:func:`uncertainty` on a task with loops (module docstring): each sample's arrays in the
    compiled task's place, every plan solved by the engine's loop solver."""
    compiled = compile_task(task)
    lv = _levels(task)
    k = len(compiled.switchable)
    plans = [compiled.plan_vector(level.autonomous) for level in lv.levels]
    plans.append(compiled.plan_vector(_optimum(task).autonomous))
    decomposable = not repeated_subtasks(compiled)
    C = np.empty((samples, len(plans)))
    S = np.empty((samples, len(plans)))
    R = np.empty(samples)
    CH = np.zeros((samples, k), np.int8)
    done = sub = 0
    while done < samples:
        m = min(chunk, samples - done)
        mc, op, oc, gf = _draw(task, compiled.ids, m, seed * 1_000_003 + sub)
        gc = np.empty((m, len(compiled.group_const)))
        AK.group_constants(op, oc, gf, compiled.group_o0, compiled.fail_out, gc)
        for r in range(m):
            ct_s = compiled.repriced(mode_cost=mc[r], group_const=gc[r], out_p=op[r])
            for j, plan in enumerate(plans):
                C[done + r, j], S[done + r, j] = _parametric.plan_value(ct_s, plan)
            if decomposable:
                choice = _parametric.best_plan(ct_s, False)
                R[done + r] = _parametric.relaxed_value(ct_s)
                if choice is not None:
                    CH[done + r] = choice
        done += m
        sub += 1
    level_costs = C[:, :-1]
    p_level, bands = _level_stats(level_costs, samples)
    p_plan = regret = None
    if decomposable:
        ok = np.isfinite(R)
        keys, counts = np.unique(CH[ok], axis=0, return_counts=True) if ok.any() else (np.zeros((0, k)), np.zeros(0))
        p_plan = {tuple(s for s, on in zip(compiled.switchable, key, strict=True) if on): float(c) / samples
                  for key, c in sorted(zip(np.asarray(keys).tolist(), counts, strict=True), key=lambda kc: -kc[1])}
        gaps = C[ok, -1] - R[ok]
        regret = float(np.mean(gaps)) if gaps.size else None
        if regret is not None and not math.isfinite(regret):
            regret = math.inf
    return UncertaintyResult(samples, tuple(level.autonomous for level in lv.levels), bands, p_level, p_plan,
                             regret, level_costs, S[:, :-1])


@register_warmup
def _warm_up() -> None:
    """A few Monte Carlo samples of a fitted toy task (loads the sampling kernels)."""
    from vaplan.testing import toy_task

    uncertainty(toy_task("fitted"), samples=4)
