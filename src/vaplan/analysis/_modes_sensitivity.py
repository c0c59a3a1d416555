"""Sensitivity of a task with more than two modes: the slope of every plan's expected cost.

The plans are the generalised ladder's levels (:func:`vaplan.planners.modes.mode_ladder`) and the
optimum over the modes (:func:`vaplan.planners.modes.mode_optimum`). For each plan and each
parameter of every declared mode (:meth:`vaplan.model.Task.parameters`), ``slope_low`` and
``slope_high`` are the left and right derivatives of the plan's E(start) in the parameter (a ``p``
moving alone, its group's failure mass absorbing the change). A parameter of a mode the plan does
not run at its node has slope 0. Under a fixed plan E is concave and piecewise linear in one
parameter (the groups are chosen per value), so the two one-sided slopes differ only at a kink.
The slopes are exact: one compiled directional pass over the plan's fixed view
(:func:`vaplan.model.fixed_view`). With loops, the first exact piece on each side of the parametric walk.

The optimum's **optimality intervals** over every plan (:func:`modes_intervals`, the definitions of
:mod:`vaplan.analysis.sensitivity`) and the **handover threshold** (:func:`modes_handover`) compare
every policy (a plan and a group at each mode with several) as an exact function of the parameter
(:class:`_Curves`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vaplan.errors import PlanError, VaplanError
from vaplan.model import MANUAL, Task
from vaplan.model._modes import fixed_view, node_modes

if TYPE_CHECKING:  # sensitivity imports this module: the interval type only for the checker
    from vaplan.analysis.sensitivity import ParamInterval

__all__ = ["ParamSlope", "PlanSlopes", "ModesSensitivityResult", "ModesInterval", "modes_sensitivity",
           "modes_intervals", "modes_handover", "modes_sensitivity_sweep"]


@dataclass(frozen=True)
class ParamSlope:
    """One parameter's left and right derivative of a plan's E(start)."""

    path: str
    value: float
    slope_low: float
    slope_high: float

    def to_dict(self) -> dict:
        """JSON-ready: a slope that is not finite (the plan never finishes) becomes ``None``."""
        return {"path": self.path, "value": self.value, "slope_low": _finite(self.slope_low),
                "slope_high": _finite(self.slope_high)}


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class PlanSlopes:
    """A plan (``name``: ``level N`` or ``optimum``), its E(start) and every parameter's slopes."""

    name: str
    modes: dict[str, str]
    expected_cost: float
    parameters: tuple[ParamSlope, ...]

    def __getitem__(self, path: str) -> ParamSlope:
        for p in self.parameters:
            if p.path == path:
                return p
        raise KeyError(path)

    def to_dict(self) -> dict:
        return {"name": self.name, "modes": dict(self.modes),
                "expected_cost": None if math.isinf(self.expected_cost) else self.expected_cost,
                "parameters": [p.to_dict() for p in self.parameters]}


@dataclass(frozen=True)
class ModesInterval:
    """An optimality interval over every modes plan: the two-mode :class:`ParamInterval` and the
    plans just past each end that flips (``flips_to``: ``{"low"/"high": {subtask: mode}}``)."""

    interval: ParamInterval
    flips_to: dict

    def to_dict(self) -> dict:
        d = self.interval.to_dict()
        if self.flips_to:
            d["flips_to"] = {side: dict(p) for side, p in self.flips_to.items()}
        return d


@dataclass(frozen=True)
class ModesSensitivityResult:
    """The slopes of every level's plan and of the optimum; ``to_dict()`` is ``vaplan sensitivity --json``
    on a file with modes of its own."""

    plans: tuple[PlanSlopes, ...]
    optimal_level: int
    intervals: tuple[ModesInterval, ...] | None = None

    @property
    def optimum(self) -> PlanSlopes:
        return self.plans[-1]

    @property
    def parameters(self) -> tuple:
        """The optimum's optimality intervals (:class:`vaplan.analysis.sensitivity.ParamInterval`;
        empty when they were not computed)."""
        return tuple(iv.interval for iv in self.intervals or ())

    def ranking(self) -> list:
        """Parameters that can flip the optimum, smallest relative change first (as two-mode
        files' :meth:`~vaplan.analysis.sensitivity.SensitivityResult.ranking`)."""
        return sorted((p for p in self.parameters if p.flips), key=lambda p: p.relative_margin)

    def flips_to(self, path: str) -> dict:
        """``{"low"/"high": modes plan}`` just past each end of ``path``'s interval that flips."""
        return next((dict(iv.flips_to) for iv in self.intervals or () if iv.interval.path == path), {})

    def to_dict(self) -> dict:
        out = {"modes_plans": [p.to_dict() for p in self.plans], "optimal_level": self.optimal_level,
               "optimum": dict(self.optimum.modes)}
        if self.intervals is not None:
            out["parameters"] = [iv.to_dict() for iv in self.intervals]
        return out


class _AcyclicSlopes:
    """One compiled directional pass per direction (:class:`vaplan.analysis.sensitivity._Probe`)."""

    def __init__(self, view: Task):
        from vaplan.analysis.sensitivity import _Probe

        self.probe = _Probe(view)
        self.none = self.probe.compiled.plan_vector(())

    def __call__(self, path: str, value: float) -> tuple[float, float]:
        probe = self.probe
        par = probe.index[path]
        nodes = probe.nodes(par)
        _, up = probe.plan_value(par, nodes, value, 1.0, self.none)
        _, down = probe.plan_value(par, nodes, value, -1.0, self.none)
        return -down + 0.0, up + 0.0


class _LoopSlopes:
    """The first exact piece of E(start) on each side (:func:`vaplan.analysis._parametric.walk`)."""

    def __init__(self, view: Task):
        from vaplan.analysis import _parametric as PA

        self.PA = PA
        self.view = view
        self.model = PA.build(view)
        self.params = PA.loop_params(view)
        self.none = np.zeros(len(self.model.switchable), np.int8)

    def _side(self, der, value: float, s: float, bound: float) -> float | None:
        rest = abs(bound - value)
        if rest <= 0.0:
            return None
        near = value + s * min(rest, 1e-3 * max(1.0, abs(value)))
        inside = value + s * 0.5 * abs(near - value)
        f = self.PA.walk(self.model, der, value, s, near, plan=self.none, support_at=inside)[0].f
        if not f.finite:
            return math.inf
        a0, a1, den, d1 = f.local(value)
        if den <= 0.0:
            return math.inf
        return (a1 * den - a0 * d1) / (den * den)

    def __call__(self, path: str, value: float) -> tuple[float, float]:
        PA = self.PA
        par = self.params[path]
        der = PA.derivative(self.model, self.view, par.kind, par.node, par.mode, par.group, par.outcome)
        lo, hi = PA.param_range(self.view, par, value)
        up = self._side(der, value, 1.0, hi)
        down = self._side(der, value, -1.0, lo)
        up = down if up is None else up  # at a range end the one slope inside it
        down = up if down is None else down
        if up is None or down is None:
            return 0.0, 0.0
        return down + 0.0, up + 0.0


def _plan_slopes(task: Task, name: str, plan: dict[str, str], paths: list[str]) -> PlanSlopes:
    from vaplan.engine import expected_cost

    e = expected_cost(task, modes=plan).expected_cost
    view = fixed_view(task, plan)
    runs = node_modes(task, plan)
    slopes = None
    out = []
    for path in paths:
        node, mode = task._locate(path)[:2]
        value = task.get(path)
        if runs.get(node) != mode:
            out.append(ParamSlope(path, value, 0.0, 0.0))
            continue
        vpath = path
        if task.nodes[node].kind == "assignable":
            vpath = f"nodes.{node}.{MANUAL}" + path[len(f"nodes.{node}.{mode}"):]
        if math.isinf(e):
            out.append(ParamSlope(path, value, math.nan, math.nan))
            continue
        if slopes is None:
            slopes = _LoopSlopes(view) if task.cyclic else _AcyclicSlopes(view)
        out.append(ParamSlope(path, value, *slopes(vpath, value)))
    return PlanSlopes(name, dict(plan), float(e), tuple(out))


def modes_sensitivity(task: Task, *, paths: list[str] | None = None, intervals: bool | None = None
                      ) -> ModesSensitivityResult:
    """The slopes of every level's plan and the optimum's E(start) in every parameter (module docstring).

    Parameters
    ----------
    task : Task
        A task with modes of its own, without loops.
    paths : list of str, optional
        Key paths as :meth:`vaplan.model.Task.parameters` names them; default all, in that order.
    intervals : bool, optional
        Also the optimum's optimality intervals over every plan (:func:`modes_intervals`); default
        when the task has at most :data:`MAX_PLANS` plans and :data:`MAX_POLICIES` policies
        (``True``: refuse a larger one).

    Returns
    -------
    ModesSensitivityResult
        One :class:`PlanSlopes` per level, then the optimum's; the intervals in ``intervals``.
    """
    from vaplan.planners.modes import mode_ladder, mode_optimum

    names = [p for p, _ in task.parameters()]
    if paths is None:
        paths = names
    else:
        for p in paths:
            task._locate(p)  # the core's one-line error for a bad path
    ladder = mode_ladder(task)
    best = mode_optimum(task)
    plans = [_plan_slopes(task, f"level {lv.level}", dict(lv.modes), paths) for lv in ladder]
    plans.append(_plan_slopes(task, "optimum", dict(best["modes"]), paths))
    level = int(np.argmin([lv.expected_cost for lv in ladder]))
    ivs = None
    if intervals is None or intervals:
        try:
            ivs = tuple(modes_intervals(task, paths=paths, plan=dict(best["modes"])))
        except PlanError:
            if intervals:
                raise
    return ModesSensitivityResult(tuple(plans), level, ivs)



# -- optimality intervals, the handover threshold ---------------------------------------------------
#: The intervals compare every plan (the product of the modes); above this many they are refused.
MAX_PLANS = 4096
#: ... and every policy (a plan and a group at each mode with several): at most this many.
MAX_POLICIES = 4096
#: Probe points compared at once (each against every policy).
CHUNK = 256


class _Family:
    """Every policy of a task with modes of its own: a plan (the product of the modes) and, at each
    mode with several outcome groups, one group (:func:`_variant`). A plan's E is the least of its
    policies' (Models I/II take the cheapest group; with loops the cheapest among those that end
    with probability 1, a policy that never ends costing +inf)."""

    def __init__(self, task: Task):
        import itertools

        from vaplan.model import choices

        ch = choices(task)
        count = math.prod(len(v) for v in ch.values())
        if count > MAX_PLANS:
            raise PlanError(f"{count} plans: optimality intervals and the handover threshold over several modes "
                            f"compare every plan, at most {MAX_PLANS}")
        self.task = task
        self.plans = [dict(zip(ch, combo, strict=True)) for combo in itertools.product(*ch.values())]
        self.runs = [node_modes(task, q) for q in self.plans]
        grouped = [(nid, m, len(md.groups)) for nid, n in task.nodes.items() for m, md in n.modes.items()
                   if len(md.groups) > 1]
        # a policy: a plan and a group at each mode with several groups that the plan runs
        self.policies = []
        for i, r in enumerate(self.runs):
            used = [(nid, m, k) for nid, m, k in grouped if r.get(nid) == m]
            for combo in itertools.product(*(range(k) for _, _, k in used)):
                self.policies.append((i, {(nid, m): g for (nid, m, _), g in zip(used, combo, strict=True)}))
                if len(self.policies) > MAX_POLICIES:
                    raise PlanError(f"more than {MAX_POLICIES} policies (plans x outcome groups): optimality "
                                    "intervals and the handover threshold over several modes compare every one")
        self.plan_of = np.array([i for i, _ in self.policies], np.int64)
        self.starts = np.searchsorted(self.plan_of, np.arange(len(self.plans)))  # every plan has a policy
        self.rows = _Rows(task, self.policies, self.runs)
        self.E = self.values(None, None, range(len(self.policies)))

    def index(self, plan: dict[str, str]) -> int:
        return self.plans.index({s: plan[s] for s in self.plans[0]}) if self.plans[0] else 0

    def plan_values(self, pol_values: np.ndarray) -> np.ndarray:
        """Each plan's E: the least of its policies'."""
        return np.minimum.reduceat(pol_values, self.starts, axis=-1)

    def values(self, path: str | None, theta: float | None, which) -> np.ndarray:
        """E of the policies ``which`` with ``path`` at ``theta`` (+inf where one never finishes)."""
        moved = self.task if path is None or theta is None else self.task.with_values({path: theta})
        return self.rows.values(moved, which)


class _Rows:
    """The policies' rows: each policy's (node -> its mode's group) as indices into a table of the
    distinct ``(node, mode, group)`` rows, built once; :meth:`values` fills the table from a task
    (the family's, or one with a parameter moved) and solves every policy at once."""

    def __init__(self, task: Task, policies: list, runs: list):
        self.ids = list(task.nodes)
        self.idx = {nid: i for i, nid in enumerate(self.ids)}
        self.keys: list[tuple[str, str, int] | None] = [None]  # row 0: a goal's (no move, no cost)
        where: dict[tuple[str, str, int], int] = {}
        self.rows = np.zeros((len(policies), len(self.ids)), np.int64)
        for k, (i, used) in enumerate(policies):
            for j, nid in enumerate(self.ids):
                if task.nodes[nid].is_goal:
                    continue
                m = runs[i][nid]
                key = (nid, m, used.get((nid, m), 0))
                if key not in where:
                    where[key] = len(self.keys)
                    self.keys.append(key)
                self.rows[k, j] = where[key]
        self.goal = np.array([task.nodes[x].is_goal for x in self.ids])
        self.start = self.idx[task.start]

    def values(self, task: Task, which) -> np.ndarray:
        """E(start) of the policies ``which`` on ``task`` (module docstring of :func:`_policy_values`)."""
        return _policy_values(task, self, np.asarray(list(which), np.int64))


def _policy_values(task: Task, rows: _Rows, which: np.ndarray) -> np.ndarray:
    """E(start) of the policies ``which``: one batched linear solve.

    Each node's row is its mode's group under the policy, with the engine's conventions (a group's
    probabilities summing past 1 rescaled; its missing mass failing, to ``failure_to`` or out of the
    task; a shortfall from rounding alone rescaled), and the step cost
    ``mu + sum p_o c_o + f failure_cost``. A policy under which some node reachable from the start
    cannot reach a goal or a failure never finishes: +inf (Storm's convention, the engine's).
    """
    from vaplan.model._task import missing_mass

    n = len(rows.ids)
    idx = rows.idx
    R = np.zeros((len(rows.keys), n + 1))
    C = np.zeros(len(rows.keys))
    for r, key in enumerate(rows.keys):
        if key is None:
            continue
        nid, mode, gi = key
        md = task.nodes[nid].modes[mode]
        g = md.groups[gi]
        for o in g.outcomes:
            R[r, idx[o.to]] += o.p
        total = float(R[r].sum())
        if total > 1.0:
            R[r] /= total
            total = 1.0
        miss = missing_mass(total)
        if miss > 0.0:
            R[r, n if g.failure_to is None else idx[g.failure_to]] += miss
        elif 0.0 < total < 1.0:
            R[r] /= total
        C[r] = md.cost + sum(o.p * o.cost for o in g.outcomes) + g.failure_probability * g.failure_cost
    if len(which) == 0:
        return np.zeros(0)
    sel = rows.rows[which]
    P = R[sel]  # (policies, n, n + 1)
    c = C[sel]
    A = P[:, :, :n] > 0.0
    out = (P[:, :, n] > 0.0) | rows.goal[None, :]
    for _ in range(n):  # which nodes can reach a goal or a failure
        nxt = out | np.any(A & out[:, None, :], axis=2)
        if np.array_equal(nxt, out):
            break
        out = nxt
    reach = np.zeros((len(which), n), bool)
    reach[:, rows.start] = True
    for _ in range(n):
        nxt = reach | np.any(A & reach[:, :, None], axis=1)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    M = np.eye(n)[None, :, :] - P[:, :, :n]
    stuck = ~out
    M[stuck] = np.eye(n)[np.nonzero(stuck)[1]]
    c[stuck] = 0.0
    E = np.linalg.solve(M, c[:, :, None])[:, rows.start, 0]
    E[np.any(reach & stuck, axis=1)] = math.inf
    return E


def _variant(task: Task, groups: dict) -> Task:
    """``task`` with each ``(node, mode)`` of ``groups`` keeping only the group named there."""
    if not groups:
        return task
    from dataclasses import replace
    from types import MappingProxyType

    nodes = dict(task.nodes)
    for (nid, m), g in groups.items():
        n = nodes[nid]
        modes = dict(n.modes)
        modes[m] = replace(modes[m], groups=(modes[m].groups[g],))
        nodes[nid] = replace(n, modes=MappingProxyType(modes))
    return replace(task, nodes=MappingProxyType(nodes))


class _Curves:
    """Every policy's E(start) as a function of one parameter ``theta`` (the others fixed).

    Under a policy (:class:`_Family`) a cost enters E affinely (E solves a linear system whose
    right-hand side is affine in the cost); a ``p`` affinely on a graph without loops and as a
    ratio of affine functions with loops (Sherman-Morrison on the one row it enters). So each
    policy's E is one such function over the parameter's open range, fitted exactly from two or
    three evaluations; a plan's E is the least of its policies', and the first value past which
    another plan is cheaper than the optimum is a root of one of the quadratics that compare two
    policies. Policies that do not run the parameter's mode at its node are constant.
    """

    def __init__(self, fam: _Family, path: str, value: float, lo: float, hi: float):
        self.fam, self.path, self.value = fam, path, value
        node, mode, gi, _, fld = fam.task._locate(path)
        self.moving = [k for k, (i, used) in enumerate(fam.policies)  # a mode's cost: every group of it
                       if fam.runs[i].get(node) == mode and (gi is None or used.get((node, mode), 0) == gi)]
        self.moebius = fld == "p" and fam.task.cyclic
        self.coef = np.zeros((len(fam.policies), 4))  # E(theta) = (a + b theta) / (d + c theta)
        self.coef[:, 0] = fam.E
        self.coef[:, 2] = 1.0
        if not self.moving:
            return
        scale = max(1.0, abs(value))
        if math.isinf(hi):
            ts = [value, value + scale, value + 2 * scale]
        else:
            ts = [lo + (hi - lo) * f for f in (0.25, 0.5, 0.75)]
        if not self.moebius:
            ts = ts[:2]
        rows = [self.fam.values(path, t, self.moving) for t in ts]
        for j, k in enumerate(self.moving):
            y = np.array([r[j] for r in rows])
            if not np.all(np.isfinite(y)):
                self.coef[k] = (math.inf, 0.0, 1.0, 0.0)
                continue
            b = (y[1] - y[0]) / (ts[1] - ts[0])
            self.coef[k] = (y[0] - b * ts[0], b, 1.0, 0.0)
            if self.moebius and not math.isclose(self.coef[k, 0] + b * ts[2], y[2], rel_tol=1e-11, abs_tol=1e-12):
                # a + b t - d y - c t y = 0 at the three points: the null vector (a pole may sit at a
                # range end, e.g. d = 0 for E ~ 1/p), the denominator made positive inside the range
                A = np.array([[1.0, t, -yy, -t * yy] for t, yy in zip(ts, y, strict=True)])
                v = np.linalg.svd(A)[2][-1]
                self.coef[k] = v if v[2] + v[3] * ts[1] > 0 else -v

    def at(self, theta) -> np.ndarray:
        """Every plan's E at ``theta`` (one value: a vector; an array of values: one row each)."""
        c = self.coef
        t = np.asarray(theta, float)[..., None]
        with np.errstate(invalid="ignore", divide="ignore"):
            out = (c[:, 0] + c[:, 1] * t) / (c[:, 2] + c[:, 3] * t)
        out = np.where(np.isinf(c[:, 0]), math.inf, out)
        return np.minimum.reduceat(out, self.fam.starts, axis=-1)  # the policies come plan by plan

    def first_cheaper(self, plan: int, u: float, s: float, bound: float) -> tuple[float, bool]:
        """From ``u`` towards ``bound``: the first value past which some plan is cheaper than
        ``plan`` beyond the tie rule, and whether one is (``(end, False)``: none is, or ``plan``
        stops finishing at ``end``)."""
        coef = self.coef
        finite = ~np.isinf(coef[:, 0])
        mine = np.flatnonzero(self.fam.plan_of == plan)
        # the rivals: the other plans' moving policies and the cheapest constant one (the other
        # constant ones never undercut it)
        other = self.fam.plan_of != plan
        moving = np.zeros(len(coef), bool)
        moving[self.moving] = True
        rivals = np.flatnonzero(other & moving & finite)
        still = np.flatnonzero(other & ~moving & finite)
        if len(still):
            rivals = np.append(rivals, still[np.argmin(coef[still, 0])])
        cands = [np.array([u, bound])]
        for k1 in mine[finite[mine]]:
            a1, b1, d1, c1 = coef[k1]
            a2, b2, d2, c2 = coef[rivals].T
            # (a2 + b2 t)(d1 + c1 t) - (a1 + b1 t)(d2 + c2 t) = qa t^2 + qb t + qc = 0
            qa, qb, qc = b2 * c1 - b1 * c2, a2 * c1 + b2 * d1 - a1 * c2 - b1 * d2, a2 * d1 - a1 * d2
            with np.errstate(invalid="ignore", divide="ignore"):
                lin = -qc / qb
                disc = np.sqrt(qb * qb - 4 * qa * qc)
                r1, r2 = (-qb + disc) / (2 * qa), (-qb - disc) / (2 * qa)
            quad = np.abs(qa) > 1e-14 * (np.abs(qb) + np.abs(qc) + 1e-300)
            cands += [lin[~quad], r1[quad], r2[quad]]
        t = np.unique(np.concatenate(cands))
        t = t[np.isfinite(t)]
        t = t[((t - u) * s > 0) & ((bound - t) * s > 0)]
        pts = np.concatenate([[u], t if s > 0 else t[::-1], [bound]])
        if math.isinf(bound):  # the unbounded end: a point past the last root
            pts[-1] = pts[-2] + s * UNBOUNDED_SPAN * max(1.0, abs(pts[-2]))
        mids = 0.5 * (pts[:-1] + pts[1:])
        self._pair = (mine, rivals)
        for j0 in range(0, len(mids), CHUNK):  # in chunks: rows x policies stays small
            j = self._first_bad(pts, mids, j0, plan)
            if j is not None:
                return j
        return bound, False

    def _pair_bad(self, theta: np.ndarray) -> np.ndarray:
        """At each ``theta``: is the plan not optimal (a rival cheaper beyond the tie rule) or
        never finishing, from the fitted functions of its policies and its rivals'."""
        mine, rivals = self._pair
        c = self.coef
        t = theta[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            em = np.where(np.isinf(c[mine, 0]), math.inf, (c[mine, 0] + c[mine, 1] * t) / (c[mine, 2] + c[mine, 3] * t))
            er = np.where(np.isinf(c[rivals, 0]), math.inf,
                          (c[rivals, 0] + c[rivals, 1] * t) / (c[rivals, 2] + c[rivals, 3] * t))
        m = np.min(em, axis=1)
        r = np.min(er, axis=1, initial=math.inf)
        tie = np.abs(m - r) <= REL_TIE * np.maximum(np.abs(m), np.abs(r))
        return ~np.isfinite(m) | ((r < m) & ~tie)

    def _first_bad(self, pts: np.ndarray, mids: np.ndarray, j0: int, plan: int):
        for j in j0 + np.flatnonzero(self._pair_bad(mids[j0: j0 + CHUNK])):
            # the fitted functions place the end; the evaluated ones fix it (rounding in a fit)
            a, b = float(pts[j]), float(mids[j])
            state = self.true_state(b, plan)
            if state == "ok":
                continue
            if self.true_state(a, plan) != "ok":
                return a, state == "flip"
            near = a + (b - a) * min(1.0, 1e-12 * max(1.0, abs(a)) / abs(b - a))
            st = self.true_state(near, plan)
            if st != "ok":  # the fitted end is the end
                return a, st == "flip"
            for _ in range(60):
                if abs(b - a) <= 1e-13 * max(1.0, abs(a)):
                    break
                m = 0.5 * (a + b)
                st = self.true_state(m, plan)
                if st == "ok":
                    a = m
                else:
                    b, state = m, st
            return a, state == "flip"
        return None

    def true_state(self, t: float, plan: int) -> str:
        """``"ok"`` (``plan`` optimal at ``t`` up to the tie rule), ``"flip"`` or ``"stops"``
        (``plan`` never finishes there), from every policy evaluated at ``t``."""
        e = self.fam.E.copy()
        if self.moving:
            e[self.moving] = self.fam.values(self.path, t, self.moving)
        bad = _bad(self.fam.plan_values(e)[None, :], plan)[0]
        if not bad:
            return "ok"
        return "flip" if math.isfinite(self.fam.plan_values(e)[plan]) else "stops"

    def best_past(self, t: float, s: float) -> int:
        """The optimal plan just past ``t`` in direction ``s`` (the first in product order on ties)."""
        step = 1e-7 * max(1.0, abs(t))
        return int(np.argmin(self.at(t + s * step)))


UNBOUNDED_SPAN = 1e9
REL_TIE = 1e-9  # vaplan.engine.REL_TIE: the one tie rule


def _bad(e: np.ndarray, plan: int) -> np.ndarray:
    """Rows of plan values where ``plan`` is not optimal (beyond the tie rule) or never finishes."""
    mine = e[:, plan]
    best = np.min(e, axis=1)
    tie = np.abs(mine - best) <= REL_TIE * np.maximum(np.abs(mine), np.abs(best))
    return ~np.isfinite(mine) | ((best < mine) & ~tie)


def _range(task: Task, path: str, value: float) -> tuple[float, float]:
    node, mode, gi, oi, fld = task._locate(path)
    if fld == "p":
        g = task.nodes[node].modes[mode].groups[gi or 0]
        others = sum(o.p for i, o in enumerate(g.outcomes) if i != oi)
        return 0.0, max(value, 1.0 - others)
    return 0.0, math.inf


def _interval(fam: _Family, path: str, plan: int):
    """The optimality interval of ``plan`` (the optimum) in ``path`` and the plans a flip leads to."""
    from vaplan.analysis.sensitivity import ParamInterval

    value = float(fam.task.get(path))
    lo_b, hi_b = _range(fam.task, path, value)
    curves = _Curves(fam, path, value, lo_b, hi_b)
    ends, flips, stops, to = {}, {}, {}, {}
    for side, s, bound in (("low", -1.0, lo_b), ("high", 1.0, hi_b)):
        end, flipped = curves.first_cheaper(plan, value, s, bound)
        stop = not flipped and end != bound
        if not flipped and not stop and not math.isinf(bound) and curves.moving:
            # at the range end itself the plan may stop finishing (a p of 0 cuts an edge)
            try:
                at_end = float(np.min([fam.values(path, bound, [k])[0] for k in curves.moving
                                       if fam.plan_of[k] == plan] or [0.0]))
            except VaplanError:
                at_end = 0.0  # outside what the format allows (a p of 0): the open end
            stop = not math.isfinite(at_end)
        ends[side], flips[side], stops[side] = end, flipped, stop
        if flipped:
            to[side] = dict(fam.plans[curves.best_past(end, s)])
    iv = ParamInterval(path, value, max(ends["low"], lo_b), min(ends["high"], hi_b), flips["low"], flips["high"],
                       stops["low"], stops["high"])
    return iv, to


def modes_intervals(task: Task, *, paths: list[str] | None = None, plan: dict[str, str] | None = None
                    ) -> list[ModesInterval]:
    """The optimality interval of the optimum over every modes plan for each parameter.

    The widest interval around the parameter's value on which the plan (default: the optimum,
    :func:`vaplan.planners.modes.mode_optimum`) stays optimal among every plan of the product of the
    modes when only that parameter moves (a ``p`` alone, its group's failure mass absorbing the
    change), clipped to the format's range; the definitions of :func:`vaplan.analysis.sensitivity`.
    Exact up to rounding (:class:`_Curves`).

    Parameters
    ----------
    task : Task
        A task with modes of its own (or two), at most :data:`MAX_PLANS` plans.
    paths : list of str, optional
        Key paths (:meth:`vaplan.model.Task.parameters`); default all, in that order.
    plan : dict, optional
        The plan whose intervals are wanted (default the optimum).

    Returns
    -------
    list of ModesInterval
        One per path (none when no plan finishes).
    """
    from vaplan.planners.modes import mode_optimum

    fam = _Family(task)
    best = dict(mode_optimum(task)["modes"]) if plan is None else dict(plan)
    i = fam.index(best)
    if not math.isfinite(fam.plan_values(fam.E)[i]):
        return []  # no plan finishes: no interval (as on two-mode files)
    if paths is None:
        paths = [p for p, _ in task.parameters()]
    out = []
    for path in paths:
        iv, to = _interval(fam, path, i)
        out.append(ModesInterval(iv, to))
    return out


def modes_handover(task: Task, path: str, *, subtask: str | None = None, direction: int | None = None) -> dict:
    """How far must ``path`` move before the optimum runs ``subtask`` at degree 1 (autonomously)?

    The walk follows the chain of optimal plans over every modes plan (each end found as in
    :func:`modes_intervals`) until one runs the subtask at a mode of degree 1, or the format's
    range ends. ``direction`` defaults to "improving", as :func:`vaplan.analysis.sensitivity.
    handover_threshold` says it (a mode of degree 1: ``p`` up, cost down; a lower one: ``p``
    down, cost up).

    Returns
    -------
    dict
        ``{"path", "subtask", "value", "threshold", "change", "plan", "modes"}``: ``plan`` the
        optimum's subtasks at degree 1 there and ``modes`` its modes (``null`` without a threshold).
    """
    from vaplan.model import choices
    from vaplan.model._modes import plan_autonomous
    from vaplan.planners.modes import mode_optimum

    node, mode, _, _, fld = task._locate(path)
    subtask = subtask or task.nodes[node].subtask
    if subtask is None or subtask not in choices(task):
        raise PlanError(f"{path}: its node has no subtask with a choice of modes; name one with subtask=")
    if direction is None:
        robot = task.modes.get(mode, 1.0) == 1.0
        direction = (1 if fld == "p" else -1) * (1 if robot else -1)
    s = float(direction)
    fam = _Family(task)
    value = float(task.get(path))
    lo_b, hi_b = _range(task, path, value)
    bound = hi_b if s > 0 else lo_b
    cur = fam.index(dict(mode_optimum(task)["modes"]))

    def answer(threshold, i):
        q = None if i is None else fam.plans[i]
        return {"path": path, "subtask": subtask, "value": value, "threshold": threshold,
                "change": None if threshold is None else threshold - value,
                "plan": None if q is None else list(plan_autonomous(task, q)), "modes": q}

    def top(i):
        return task.modes[fam.plans[i][subtask]] == 1.0

    if top(cur):
        return answer(value, cur)
    curves = _Curves(fam, path, value, lo_b, hi_b)
    u = value
    for _ in range(len(fam.plans) + 1):
        end, flipped = curves.first_cheaper(cur, u, s, bound)
        if not flipped:
            return answer(None, None)
        nxt = curves.best_past(end, s)
        if nxt == cur:
            return answer(None, None)
        if top(nxt):
            return answer(end, nxt)
        cur, u = nxt, end
    return answer(None, None)  # pragma: no cover - each step moves to another plan


def _sweep_job(task: Task, paths: tuple[str, ...]):
    return modes_sensitivity(task, paths=list(paths))


def modes_sweep_jobs(task: Task, *, chunk: int = 16) -> list[tuple[str, ...]]:
    """The jobs of :func:`modes_sensitivity_sweep`: ``chunk`` parameter paths a job, in order."""
    paths = [p for p, _ in task.parameters()]
    return [tuple(paths[i: i + chunk]) for i in range(0, len(paths), chunk)] or [()]


def modes_sensitivity_sweep(task: Task, *, chunk: int = 16, **run) -> ModesSensitivityResult:
    """:func:`modes_sensitivity` with the parameters split into jobs of ``chunk`` paths
    (:func:`vaplan.parallel.run_jobs`: in this process, or on Dask with ``run``'s options), merged in
    the task's parameter order: the same result as one call."""
    from dataclasses import replace

    from vaplan.parallel import run_jobs, task_shared

    jobs = modes_sweep_jobs(task, chunk=chunk)
    parts = run_jobs(_sweep_job, jobs, shared=task_shared(task), **run)
    plans = tuple(replace(pl, parameters=tuple(x for part in parts for x in part.plans[k].parameters))
                  for k, pl in enumerate(parts[0].plans))
    ivs = None if parts[0].intervals is None else tuple(x for part in parts for x in part.intervals or ())
    return replace(parts[0], plans=plans, intervals=ivs)
