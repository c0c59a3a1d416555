"""The thesis' optimality diagnostics for the VAP+ ladder (Ch. 3.4.1, 3.4.2; Tables 5.5, 5.6).

These are the thesis' **heuristics**, not the exact optimality test: :func:`vaplan.optimum` is
(it is computed alongside and every disagreement is listed in :attr:`Diagnostics.disagreements`).
The thesis writes them with integrals over the subtask index and derivatives of discrete sequences;
the precise discrete definitions used here (also in docs/analysis.md, next to each equation) are:

Greedy order (Eq. 3.26)
    ``j = 1..K`` is the order in which Alg. 3.1 switches subtasks: subtask ``P_j`` is
    ``levels[j].switched`` of :func:`vaplan.levels`.
Module cost ``mu(A_j)``, ``mu(M_j)``
    The expected cost of *one execution* of the subtask's module, its successors excluded: summed
    over the subtask's nodes that offer the mode, ``cost + sum_o p_o cost_o + (1 - sum_o p_o)
    failure_cost`` of the outcome group the engine takes there (the cheapest, Eq. 3.13-3.15; on loops
    the group's failure continues at ``failure_to``, whose E enters the choice, not the price). ``A_j``
    is priced under the plan of level ``j`` (where it is switched on), ``M_j`` under level ``j-1``
    (the last level where it runs manually); the plan matters only through the group choice.
f_H (Eq. 3.26, 3.31)
    The points ``(mu(A_j), mu(M_j))``, ``j = 1..K``, and the least-squares polynomial
    ``f_H(x) ~ mu(M)`` in ``x = mu(A)`` of degree ``min(degree, distinct mu(A) - 1)`` (default 2).
delta-mu(M_j)
    The spread of ``mu(M_j)`` across operators: each operator's ``mu(M_j)`` is computed from that
    operator's fitted task (the trial store fitted per operator with :func:`vaplan.data.fit_groups`,
    or one task file per operator); the spread is the sample standard deviation (``ddof=1``;
    ``spread="range"``: max - min) over the operators whose manual modules of ``P_j`` were observed,
    ``None`` with fewer than two.
Eq. 3.36, per level ``L = 1..K`` (Table 5.5)
    ``mu'(A_L)`` is the discrete derivative of the sequence ``mu(A_j)`` at ``j = L``
    (:func:`numpy.gradient`: central differences inside, one-sided at the ends; 0 when K = 1);
    ``int_{L+1}^K delta-mu(M_j) dj`` is the unit-step sum ``sum_{j=L+1}^K delta-mu(M_j)`` (0 at
    ``L = K``); the right-hand side is ``mu(A_L) * ln(f_H(mu(A_L))) * sum`` (``None`` when the fit
    is not positive there or a spread is missing); the difference is ``|mu' - rhs|``. The thesis
    reads the level with the smallest difference as the predicted optimum (Table 5.5 discussion).
Envelope f'_H and reductions r_j (Eq. 3.37-3.39)
    Reductions only lower points. Non-increasing along ``j``: ``f'_H(j) = min_{i <= j} mu(M_i)``;
    non-decreasing: ``f'_H(j) = min_{i >= j} mu(M_i)``; ``direction="auto"`` takes the one with the
    smaller total ``sum_j ln(1 / r_j)`` (ties: the sign of the least-squares slope of ``mu(M_j)``
    on ``j``, then non-increasing). ``r_j = f'_H(j) / mu(M_j)`` (1 where ``mu(M_j) = 0``); Eq. 3.39's
    loss is ``(1 - r_j) mu(P)``.
Robustness, Eq. 3.44 per reduced ``j`` and Eq. 3.45 overall (Table 5.6)
    ``mu(P)`` is E(start) of the VAP+ optimal level's plan. The ratio written
    ``prod_{i<=j} mu(M_i) / mu(P)`` is read as the *cumulative sum* ``sum_{i<=j} mu(M_i) / mu(P)``:
    that is what Table 5.6's column holds (its rows grow by ``mu(M_j) / 79`` each, and its bottom
    line ``0.825^3 = 0.562``, ``1.124^4 = 1.597`` uses the last row to the power ``s``). Eq. 3.44:
    ``(1 - r_j) / r_j < ratio_j``; Eq. 3.45: ``prod (1 - r_j) / r_j < ratio_K ** s`` over the ``s``
    reduced points. Verdict: ``"monotone"`` (no reduction needed), ``"holds"`` or ``"fails"``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from vaplan._checks import check_choice, check_int
from vaplan.engine import expected_cost, ties
from vaplan.errors import InputError
from vaplan.model import AUTONOMOUS, MANUAL, Task
from vaplan.planners import LevelsResult, OptimumResult
from vaplan.planners import levels as _levels
from vaplan.planners import optimum as _optimum

__all__ = ["FHPoint", "BalanceRow", "RobustnessRow", "Diagnostics", "diagnostics", "module_cost", "plot_fh",
           "robustness_condition", "SPREADS", "DIRECTIONS"]

SPREADS = ("std", "range")
DIRECTIONS = ("auto", "non-increasing", "non-decreasing")


def module_cost(task: Task, subtask: str, mode: str, autonomous: Sequence[str]) -> float | None:
    """``mu(X)``: expected cost of one execution of ``subtask``'s ``mode`` module (module docstring),
    the outcome group chosen as the engine does under the plan ``autonomous``; ``None`` if no node of
    the subtask offers the mode."""
    E = expected_cost(task, autonomous=[s for s in autonomous if s in task.switchable]).nodes
    total, found = 0.0, False
    for nid in task.nodes_of.get(subtask, ()):
        m = task.nodes[nid].modes.get(mode)
        if m is None:
            continue
        found = True
        best = local = None
        for g in m.groups:
            fail = g.failure_probability
            back = getattr(g, "failure_to", None)  # on loops the failure continues somewhere
            v = (sum(o.p * (o.cost + E[o.to]) for o in g.outcomes)
                 + fail * (g.failure_cost + (E[back] if back is not None and fail > 0 else 0.0)))
            if best is None or v < best:
                best = v
                local = m.cost + sum(o.p * o.cost for o in g.outcomes) + fail * g.failure_cost
        total += m.cost if local is None else local
    return total if found else None


@dataclass(frozen=True)
class FHPoint:
    """One point of f_H in the greedy order (``j`` 1-based), its fit, envelope and reduction."""

    j: int
    subtask: str
    mu_a: float
    mu_m: float
    delta_mu: float | None
    fit: float
    envelope: float
    r: float
    operators: int


@dataclass(frozen=True)
class BalanceRow:
    """Table 5.5 row, Eq. 3.36 at level ``L``: ``mu'``, ``mu ln(f_H) int delta-mu`` and their
    ``|difference|`` (the level where they balance best is :attr:`Diagnostics.closest_level`)."""

    level: int
    subtask: str
    mu_prime: float
    rhs: float | None
    difference: float | None


#: :class:`BalanceRow` under its equation number, for callers written against it.
Eq336Row = BalanceRow


@dataclass(frozen=True)
class RobustnessRow:
    """Table 5.6 row: ``mu(M_j)``, ``(1 - r_j) / r_j`` (None when not reduced), the ratio
    ``sum_{i<=j} mu(M_i) / mu(P)`` and whether Eq. 3.44 holds for this row (None when not reduced)."""

    j: int
    subtask: str
    mu_m: float
    odds: float | None
    ratio: float
    holds: bool | None


@dataclass(frozen=True)
class Diagnostics:
    """Everything of Ch. 3.4 / Tables 5.5-5.6 for one task, plus the exact optimum to compare.

    ``balance`` holds Eq. 3.36 per level (Table 5.5) and ``closest_level`` the level where its two
    sides are closest; ``robustness`` holds Eq. 3.44 per point (Table 5.6) and ``robustness_lhs`` <
    ``robustness_rhs`` is Eq. 3.45.
    """

    task: str
    units: str | None
    order: tuple[str, ...]
    points: tuple[FHPoint, ...]
    fit_coefficients: tuple[float, ...]
    spread: str
    spread_source: str
    balance: tuple[BalanceRow, ...]
    closest_level: int | None
    mu_prime_monotone: bool
    direction: str
    fh_monotone: bool
    plan_cost: float
    robustness: tuple[RobustnessRow, ...]
    reductions: int
    robustness_lhs: float | None
    robustness_rhs: float | None
    verdict: str
    levels: LevelsResult = field(repr=False)
    optimum: OptimumResult = field(repr=False)
    greedy_gap: float = 0.0
    disagreements: tuple[str, ...] = ()

    @property
    def optimal_level(self) -> int:
        return self.levels.optimal_level

    @property
    def closest_level_unknown(self) -> str | None:
        """Why :attr:`closest_level` is None, in words (None when it is known)."""
        if self.closest_level is not None:
            return None
        if not self.balance:
            return "no switchable subtask"
        if self.spread_source == "none":
            return "no operator spread: give a trial store or one task file per operator"
        missing = [r.level for r in self.balance if r.difference is None]
        unknown = [p for p in self.points if p.delta_mu is None]
        out = []
        spread = [L for L in missing if any(p.j > L for p in unknown)]
        if spread:
            out.append(f"no value at {_levels_phrase(spread)}: delta-mu(M_j) is unknown for "
                       f"{', '.join(p.subtask for p in unknown)} (fewer than two operators with observed manual "
                       "modules)")
        fit = [L for L in missing if L not in spread]
        if fit:
            out.append(f"no value at {_levels_phrase(fit)}: the fit f_H is not positive there, so ln(f_H) is "
                       "undefined")
        return "; ".join(out)

    # The thesis' equation-number names of the fields above, for callers written against them.
    eq336 = property(lambda self: self.balance)
    eq336_level = property(lambda self: self.closest_level)
    eq336_unknown = property(lambda self: self.closest_level_unknown)
    lhs_345 = property(lambda self: self.robustness_lhs)
    rhs_345 = property(lambda self: self.robustness_rhs)

    def fit_at(self, x) -> np.ndarray:
        """The fitted f_H at ``x`` (values of mu(A))."""
        return np.polyval(np.asarray(self.fit_coefficients), np.asarray(x, float))

    def to_dict(self) -> dict:
        return {
            "task": self.task, "units": self.units, "heuristic": True,
            "order": list(self.order),
            "f_H": {"points": [{"j": p.j, "subtask": p.subtask, "mu_A": p.mu_a, "mu_M": p.mu_m,
                                "delta_mu_M": p.delta_mu, "operators": p.operators, "fit": p.fit,
                                "envelope": p.envelope, "r": p.r} for p in self.points],
                    "fit_coefficients": list(self.fit_coefficients), "direction": self.direction,
                    "monotone": self.fh_monotone},
            "spread": self.spread, "spread_source": self.spread_source,
            "eq_3_36": {"rows": [{"level": r.level, "subtask": r.subtask, "mu_prime": r.mu_prime, "rhs": r.rhs,
                                  "difference": r.difference} for r in self.balance],
                        "closest_level": self.closest_level, "closest_level_unknown": self.closest_level_unknown,
                        "mu_prime_monotone": self.mu_prime_monotone},
            "robustness": {"plan_cost": self.plan_cost,
                           "rows": [{"j": r.j, "subtask": r.subtask, "mu_M": r.mu_m, "odds": _j(r.odds),
                                     "ratio": _j(r.ratio), "holds": r.holds} for r in self.robustness],
                           "reductions": self.reductions, "lhs": _j(self.robustness_lhs), "rhs": _j(self.robustness_rhs),
                           "verdict": self.verdict},
            "vap_optimal_level": self.levels.optimal_level,
            "vap_optimal_cost": self.levels.levels[self.levels.optimal_level].expected_cost,
            "optimum": {"autonomous": list(self.optimum.autonomous), "expected_cost": self.optimum.expected_cost,
                        "method": self.optimum.method},
            "greedy_gap": self.greedy_gap,
            "disagreements": list(self.disagreements),
        }


def _levels_phrase(levels: Sequence[int]) -> str:
    return f"level{'s' if len(levels) > 1 else ''} {', '.join(map(str, levels))}"


def _j(x):
    """JSON-safe number: non-finite -> None (strict JSON has no Infinity/NaN)."""
    return None if x is None or not math.isfinite(x) else float(x)


def _monotone(x: np.ndarray) -> bool:
    d = np.diff(x)
    return bool((d >= 0).all() or (d <= 0).all())


def _envelope(f: np.ndarray, direction: str) -> tuple[np.ndarray, str]:
    down = np.minimum.accumulate(f)
    up = np.minimum.accumulate(f[::-1])[::-1]
    if direction == "non-increasing":
        return down, direction
    if direction == "non-decreasing":
        return up, direction

    def cost(env):
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(f > 0, env / np.where(f > 0, f, 1), 1.0)
        return float(np.sum(-np.log(np.maximum(r, 1e-300))))

    cd, cu = cost(down), cost(up)
    if not math.isclose(cd, cu, rel_tol=1e-12, abs_tol=1e-15):
        return (down, "non-increasing") if cd < cu else (up, "non-decreasing")
    slope = np.polyfit(np.arange(len(f)), f, 1)[0] if len(f) > 1 else 0.0
    return (up, "non-decreasing") if slope > 0 else (down, "non-increasing")


def _operator_tasks(task: Task, operators, store) -> tuple[dict[str, tuple[Task, set | None]], str]:
    out: dict[str, tuple[Task, set | None]] = {}
    source = "none"
    if store is not None:
        from vaplan.analysis._store import operator_fits

        for name, fr in operator_fits(task, store).items():
            seen = {(m.node, m.mode) for m in fr.modes if m.observed}
            out[name] = (fr.task, seen)
        source = "store"
    if operators:
        for name, t in operators.items():
            out[str(name)] = (t, None)
        source = "operator files" if store is None else "store + operator files"
    return out, source


def diagnostics(task: Task, *, operators: Mapping[str, Task] | None = None, store=None, spread: str = "std",
                degree: int = 2, direction: str = "auto") -> Diagnostics:
    """Compute f_H, Eq. 3.36 (Table 5.5), f'_H, r_j and Eq. 3.44/3.45 (Table 5.6) for ``task``.

    Parameters
    ----------
    task : Task
        The (average-operator) task.
    operators : mapping name -> Task, optional
        One fitted task per operator (same structure), for delta-mu(M_j).
    store : path, URL, TrialStore or pyarrow.Table, optional
        Trial events; fitted per operator (:func:`vaplan.data.fit_groups` by ``operator``).
    spread : "std" or "range"
        How delta-mu(M_j) measures the spread across operators.
    degree : int
        Degree of the least-squares polynomial f_H(mu(A)).
    direction : "auto", "non-increasing" or "non-decreasing"
        Monotonicity the envelope f'_H enforces.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> from vaplan.analysis.diagnostics import diagnostics
    >>> d = diagnostics(vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml"))
    >>> d.order[0], d.verdict in ("monotone", "holds", "fails")
    ('P1', True)
    """
    check_choice(spread, "spread", SPREADS, place="--spread")
    check_choice(direction, "direction", DIRECTIONS, place="--direction")
    degree = check_int(degree, "degree", low=0, place="--degree")
    lv = _levels(task)
    best = _optimum(task)
    K = len(lv.levels) - 1
    order = tuple(s for j in range(1, K + 1) if (s := lv.levels[j].switched) is not None)  # every level > 0 switches one
    plans = [lv.levels[j].autonomous for j in range(K + 1)]
    mu_a = np.array([module_cost(task, s, AUTONOMOUS, plans[j + 1]) or 0.0 for j, s in enumerate(order)])
    mu_m = np.array([module_cost(task, s, MANUAL, plans[j]) or 0.0 for j, s in enumerate(order)])

    op_tasks, source = _operator_tasks(task, operators, store)
    per_op = []
    for name, (t, seen) in op_tasks.items():
        row = []
        for j, s in enumerate(order):
            nodes = [n for n in t.nodes_of.get(s, ()) if MANUAL in t.nodes[n].modes] if s in t.subtasks else []
            ok = bool(nodes) and (seen is None or all((n, MANUAL) in seen for n in nodes))
            try:
                row.append(module_cost(t, s, MANUAL, plans[j]) if ok else None)
            except Exception as exc:  # a different structure: name the operator
                raise InputError(f"operator {name}: {exc}") from None
        per_op.append(row)
    deltas: list[float | None] = []
    counts: list[int] = []
    for j in range(K):
        vals = np.array([r[j] for r in per_op if r[j] is not None], float)
        counts.append(len(vals))
        if len(vals) < 2:
            deltas.append(None)
        else:
            deltas.append(float(np.std(vals, ddof=1)) if spread == "std" else float(vals.max() - vals.min()))
    if not op_tasks:
        source = "none"

    # f_H fit (Eq. 3.31): polynomial in mu(A)
    distinct = len(np.unique(mu_a))
    deg = max(0, min(degree, distinct - 1))
    coef = np.polyfit(mu_a, mu_m, deg) if K else np.zeros(1)
    fitted = np.polyval(coef, mu_a) if K else np.zeros(0)

    # Eq. 3.36 per level
    mu_prime = np.gradient(mu_a) if K >= 2 else np.zeros(K)
    rows = []
    for L in range(1, K + 1):
        tail = deltas[L:]
        rhs = None
        if op_tasks and all(d is not None for d in tail) and fitted[L - 1] > 0:
            rhs = float(mu_a[L - 1] * math.log(fitted[L - 1]) * sum(d for d in tail if d is not None))
        diff = None if rhs is None else abs(float(mu_prime[L - 1]) - rhs)
        rows.append(BalanceRow(L, order[L - 1], float(mu_prime[L - 1]), rhs, diff))
    diffs = [r.difference for r in rows]
    eq_level = None if not rows or any(d is None for d in diffs) else 1 + int(np.argmin(np.array(diffs, float)))

    # envelope and reductions (Eq. 3.37-3.39)
    env, used_dir = _envelope(mu_m, direction) if K else (np.zeros(0), "non-increasing")
    r = np.where(mu_m > 0, env / np.where(mu_m > 0, mu_m, 1.0), 1.0)
    points = tuple(FHPoint(j + 1, order[j], float(mu_a[j]), float(mu_m[j]), deltas[j], float(fitted[j]),
                           float(env[j]), float(r[j]), counts[j]) for j in range(K))

    # robustness (Eq. 3.44 / 3.45)
    mu_p = float(lv.levels[lv.optimal_level].expected_cost)
    rob, s, lhs, rhs345, verdict = robustness_condition(mu_m, r, mu_p, order)

    mono_p = _monotone(mu_prime) if K else True
    fh_mono = s == 0
    gap = float(lv.levels[lv.optimal_level].expected_cost - best.expected_cost)
    if ties(lv.levels[lv.optimal_level].expected_cost, best.expected_cost):
        gap = 0.0
    notes = _disagreements(lv, best, gap, eq_level, mono_p, verdict)
    return Diagnostics(task.name, task.units, order, points, tuple(float(c) for c in coef), spread, source,
                       tuple(rows), eq_level, mono_p, used_dir, fh_mono, mu_p, tuple(rob), s, lhs, rhs345, verdict,
                       lv, best, gap, tuple(notes))


def robustness_condition(mu_m, r, plan_cost: float, subtasks: Sequence[str] | None = None):
    """Eq. 3.44 per reduced point and Eq. 3.45 overall (Table 5.6), as defined in the module docstring.

    Returns ``(rows, s, lhs, rhs, verdict)``: the :class:`RobustnessRow` per ``j``, the number of
    reduced points ``s``, ``prod (1 - r_j) / r_j``, ``ratio_K ** s`` (both None when ``s = 0``) and
    ``"monotone"``, ``"holds"`` or ``"fails"``.
    """
    mu_m = np.asarray(mu_m, float)
    r = np.asarray(r, float)
    K = len(mu_m)
    names = list(subtasks) if subtasks is not None else [str(j + 1) for j in range(K)]
    ratio = np.cumsum(mu_m) / plan_cost if plan_cost > 0 else np.full(K, math.inf)
    rows, odds_all = [], []
    for j in range(K):
        if r[j] < 1.0:
            odds = float((1 - r[j]) / r[j]) if r[j] > 0 else math.inf
            odds_all.append(odds)
            rows.append(RobustnessRow(j + 1, names[j], float(mu_m[j]), odds, float(ratio[j]), bool(odds < ratio[j])))
        else:
            rows.append(RobustnessRow(j + 1, names[j], float(mu_m[j]), None, float(ratio[j]), None))
    s = len(odds_all)
    if s == 0:
        return tuple(rows), 0, None, None, "monotone"
    lhs = float(np.prod(odds_all))
    rhs = float(ratio[-1] ** s)
    return tuple(rows), s, lhs, rhs, "holds" if lhs < rhs else "fails"


def _disagreements(lv: LevelsResult, best: OptimumResult, gap: float, eq_level, mono_p: bool,
                   verdict: str) -> list[str]:
    out = []
    L = lv.optimal_level
    on_ladder = any(set(x.autonomous) == set(best.autonomous) for x in lv.levels)
    predicted_global = mono_p and verdict in ("monotone", "holds")
    if gap > 0:
        msg = (f"the VAP+ optimal level {L} (E = {lv.levels[L].expected_cost:.6g}) misses the exact optimum "
               f"(E = {best.expected_cost:.6g}, autonomous {{{', '.join(best.autonomous)}}}) by {gap:.6g}")
        if not on_ladder:
            msg += "; that plan is not a level of the ladder"
        if predicted_global:
            msg += "; the thesis' conditions (Theorems 1 and 2) predicted a global optimum"
        out.append(msg)
    elif not predicted_global:
        why = "mu' is not monotone" if not mono_p else "the robustness condition (Eq. 3.45) fails"
        out.append(f"{why}, yet the VAP+ optimal level {L} is the exact optimum (the conditions are sufficient, "
                   "not necessary)")
    if eq_level is not None and eq_level != L:
        out.append(f"Eq. 3.36 is closest to equality at level {eq_level}, but the VAP+ optimal level is {L}")
    return out


def plot_fh(diag: Diagnostics, path, *, title: str | None = None) -> str:
    """Fig. 5.2-style plot: the f_H points ``(mu(A_j), mu(M_j))`` labelled by ``j`` and subtask, the
    fitted curve and the envelope points f'_H where a reduction lowers a point."""
    import os

    from vaplan.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    xa = np.array([p.mu_a for p in diag.points])
    ym = np.array([p.mu_m for p in diag.points])
    if len(xa):
        lo, hi = float(xa.min()), float(xa.max())
        pad = 0.05 * (hi - lo or max(abs(hi), 1.0))
        xs = np.linspace(lo - pad, hi + pad, 200)
        ax.plot(xs, diag.fit_at(xs), "-", color="tab:blue", lw=1.4,
                label=f"fit f_H (degree {len(diag.fit_coefficients) - 1})")
        ax.plot(xa, ym, "o", color="tab:blue", label="(mu(A_j), mu(M_j))")
        for p in diag.points:
            ax.annotate(f"{p.j}:{p.subtask}", (p.mu_a, p.mu_m), textcoords="offset points", xytext=(4, 5), fontsize=8)
            if p.r < 1:
                ax.annotate("", (p.mu_a, p.envelope), (p.mu_a, p.mu_m),
                            arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 1})
        red = [p for p in diag.points if p.r < 1]
        if red:
            ax.plot([p.mu_a for p in red], [p.envelope for p in red], "s", mfc="none", color="tab:red",
                    label=f"envelope f'_H ({diag.direction} in j)")
    units = f" ({diag.units})" if diag.units else ""
    ax.set_xlabel(f"mu(A_j), autonomous module cost{units}")
    ax.set_ylabel(f"mu(M_j), manual module cost{units}")
    ax.set_title(title or f"{diag.task}\nf_H in the greedy order (thesis heuristic, Eq. 3.26/3.31)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    from vaplan._files import save_figure

    save_figure(fig, path)
    plt.close(fig)
    return os.fspath(path)
