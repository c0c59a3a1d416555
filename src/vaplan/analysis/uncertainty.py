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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vaplan.analysis import _kernels as AK
from vaplan.engine import compile_task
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
    each of shape (n, ...), in :func:`vaplan.engine.compile_task` order."""
    ct = compile_task(task)
    rng = np.random.default_rng(seed)
    mode_cost, out_p, out_cost, group_fail = [], [], [], []
    for nid in ct.ids:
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
                    out_p.append(np.tile(ps, (n, 1)))
                else:
                    if fail == 0.0:
                        alpha = alpha[:-1]
                    alpha = np.maximum(alpha, 1e-6)
                    draw = rng.dirichlet(alpha, n)
                    out_p.append(draw[:, : len(ps)])
                for o in g.outcomes:
                    out_cost.append(_gamma(rng, o.cost, o.annotations.get("cost_ci"), n))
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

    def to_dict(self) -> dict:
        return {
            "samples": self.samples,
            "levels": [
                {"level": L, "autonomous": list(a), "low": float(b[0]), "median": float(b[1]), "high": float(b[2]),
                 "p_optimal": float(p)}
                for L, (a, b, p) in enumerate(zip(self.levels, self.bands, self.p_level_optimal, strict=True))
            ],
            "plans": None if self.p_plan_optimal is None else [
                {"autonomous": list(k), "p_optimal": v} for k, v in self.p_plan_optimal.items()],
            "expected_regret": self.expected_regret,
        }


def uncertainty(task: Task, *, samples: int = 1000, seed: int = 0, chunk: int = 2000) -> UncertaintyResult:
    """Propagate parameter posteriors (module docstring) through the ladder and the optimum.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> from vaplan.analysis import uncertainty
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> res = uncertainty(task, samples=200)
    >>> bool(abs(res.p_level_optimal.sum() - 1) < 1e-9)
    True
    """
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
    return UncertaintyResult(samples, tuple(level.autonomous for level in lv.levels), bands, p_level, p_plan,
                             regret, level_costs)
