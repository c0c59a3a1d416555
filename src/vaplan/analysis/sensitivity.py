"""Sensitivity of the optimal plan to each module parameter (thesis 7.3: "sensitive nodes").

For a parameter ``theta`` (a mode cost, an outcome ``p`` or cost, a failure cost) let ``P*`` be the
exact optimum (:func:`vaplan.optimum`). The *optimality interval* is the widest interval
``[low, high]`` containing the current value on which ``P*`` stays optimal when only ``theta`` moves
(a ``p`` moves alone, its group's failure mass ``1 - sum p`` absorbing the change), clipped to the
format's range (``p`` in ``[0, 1 - sum of the other p]``, costs ``>= 0``; ``high = inf`` when no upper
bound is met up to ``value + 1e9 * max(1, |value|)``).

Exact method. ``theta`` enters one node linearly, so under a fixed *policy* (a mode and an outcome
group at every node) E(start) is affine in ``theta``; the optimum ``E*(theta)`` is the lower envelope
of these lines (concave, piecewise linear) and ``E_P*(theta)`` the envelope of ``P*``'s policies.
Walking from the value in one direction, with ``A(theta)`` the line of ``P*``'s active policy of
smallest directional slope, ``P*`` is optimal exactly as long as ``E* >= A``; the end of that
stretch is found by Newton (Eisner-Severance) steps: intersect ``A`` with the line of the policy
optimal at the far end, evaluate the optimum there, repeat - finitely many steps, exact up to
rounding. At a kink of ``A`` the walk continues while ``P*``'s directional slope does not exceed the
optimum's. Values and directional derivatives come from one compiled pass over the parameter's
node and its ancestors (:func:`vaplan.engine.kernels.eval_dir`). When subtasks label several
switchable nodes the optimum at each probe is found by the core's branch and bound; the optimum's
slope is then that of the plan it returns (if several plans tie there, the walk may stop at the
tie: a conservative bound).

Tasks with loops (a cycle or a ``failure_to``). E is no longer piecewise linear in a ``p``: a
geometric restart gives ``E = c / p``. Under a fixed choice of mode and group at every node, E of
every node is a ratio of affine functions of the parameter (Sherman-Morrison on the one row it
enters), with no pole inside the parameter's range; the optimum switches choice only where a
Bellman gap - a quadratic over a positive denominator - changes sign. The exact method
(:mod:`vaplan.analysis._parametric`) walks from root to root of those quadratics (parametric policy
iteration), for the plan (its modes fixed, groups free) and for the optimum over plans (every mode
free when each subtask labels one switchable node; else every plan, walked one by one, once the
relaxation shows a possible flip), and ends the interval where the optimum drops below the plan
beyond the tie rule. A plan that never finishes is never optimal: where the plan's E becomes +inf
(only at an end of a ``p``'s range, where the support of the chain changes) the interval stops
with ``stops_finishing_low/high``; if no plan finishes at all, ``expected_cost`` is +inf and no
interval is reported.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaplan._checks import clamp_probability
from vaplan.analysis import _parametric
from vaplan.analysis._modes_sensitivity import ModesSensitivityResult, modes_sensitivity
from vaplan.analysis._params import (
    COST,
    FAILURE,
    OUT_P,
    Param,
    ParamIndex,
    group_const,
    predecessors,
)
from vaplan.engine import compile_task, ties
from vaplan.engine import kernels as AK
from vaplan.errors import PlanError
from vaplan.model import Task
from vaplan.model._task import missing_mass
from vaplan.parallel import register_warmup
from vaplan.planners import levels as _levels
from vaplan.planners import optimum as _optimum
from vaplan.planners.optimum import METHODS, repeated_subtasks

__all__ = ["ParamInterval", "SensitivityResult", "Threshold", "sensitivity", "handover_threshold", "flip_plans",
           "tornado_plot"]

UNBOUNDED_SPAN = 1e9
MAX_STEPS = 200
NUDGE = 1e-7  # relative step used to confirm a flip found from the slopes


@dataclass(frozen=True)
class ParamInterval:
    """The optimality interval of one parameter.

    ``flips_low`` / ``flips_high``: the plan stops being optimal at that end (False when the end is
    the format's range limit or unbounded). ``stops_finishing_low`` / ``_high``: at that end the
    plan's expected cost becomes +inf (it no longer finishes with probability 1; the end is then
    excluded: a plan that never finishes is never optimal). ``margin``: the smallest move that flips
    the plan (``inf`` if none); ``relative_margin``: ``margin / max(|value|, tiny)``.
    """

    path: str
    value: float
    low: float
    high: float
    flips_low: bool
    flips_high: bool
    stops_finishing_low: bool = False
    stops_finishing_high: bool = False

    @property
    def margin(self) -> float:
        m = math.inf
        if self.flips_low:
            m = min(m, self.value - self.low)
        if self.flips_high:
            m = min(m, self.high - self.value)
        return m

    @property
    def relative_margin(self) -> float:
        return self.margin / max(abs(self.value), 1e-12)

    @property
    def flips(self) -> bool:
        """Whether some value in range flips the plan (at ``low`` or at ``high``)."""
        return self.flips_low or self.flips_high

    def end(self, side: str) -> str:
        """What happens at the ``"low"`` or ``"high"`` end: ``"flip"`` (another plan is optimal
        beyond it), ``"stops finishing"`` (the plan no longer ends with probability 1 there),
        ``"unbounded"`` or ``"range end"`` (the format's limit, e.g. a cost of 0 or a p of 1)."""
        if self.flips_low if side == "low" else self.flips_high:
            return "flip"
        if self.stops_finishing_low if side == "low" else self.stops_finishing_high:
            return "stops finishing"
        return "unbounded" if side == "high" and math.isinf(self.high) else "range end"

    def to_dict(self) -> dict:
        """JSON-ready: an unbounded ``high`` (``inf`` here) becomes ``None`` (JSON ``null``), so the
        output is strict JSON (``Infinity`` is not). ``low_end`` / ``high_end`` say what each end
        is (:meth:`end`); ``margin`` is the smallest move that flips the plan (``null``: none
        does) and ``relative_margin`` that move over ``|value|`` (``null`` also at a value of 0)."""
        high = None if math.isinf(self.high) else self.high
        margin = None if math.isinf(self.margin) else self.margin
        out = {"path": self.path, "value": self.value, "low": self.low, "high": high,
               "low_end": self.end("low"), "high_end": self.end("high"), "margin": margin,
               "relative_margin": None if margin is None or self.value == 0 else self.relative_margin}
        if self.stops_finishing_low or self.stops_finishing_high:
            out["stops_finishing_low"] = self.stops_finishing_low
            out["stops_finishing_high"] = self.stops_finishing_high
        return out


@dataclass(frozen=True)
class SensitivityResult:
    """Optimality intervals of every parameter; ``to_dict()`` is ``vaplan sensitivity --json``."""

    plan: tuple[str, ...]
    optimal_level: int
    expected_cost: float
    parameters: tuple[ParamInterval, ...]
    success_probability: float | None = None
    loops: bool = False

    def __post_init__(self) -> None:
        if self.success_probability is not None:
            object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    def ranking(self) -> list[ParamInterval]:
        """Parameters that can flip the plan, smallest relative change first."""
        return sorted((p for p in self.parameters if p.flips_low or p.flips_high), key=lambda p: p.relative_margin)

    def __getitem__(self, path: str) -> ParamInterval:
        for p in self.parameters:
            if p.path == path:
                return p
        raise KeyError(path)

    def to_dict(self) -> dict:
        """The JSON of ``vaplan sensitivity --json``: ``plan``, ``optimal_level``, ``parameters``
        (one :meth:`ParamInterval.to_dict` each); on a task with loops also ``expected_cost``
        (``null`` when no plan finishes) and ``success_probability``."""
        out: dict[str, Any] = {"plan": list(self.plan), "optimal_level": self.optimal_level,
                               "parameters": [p.to_dict() for p in self.parameters]}
        if self.loops:  # the loop-only keys (an acyclic task's JSON has none of them)
            out["expected_cost"] = None if math.isinf(self.expected_cost) else self.expected_cost
            out["success_probability"] = self.success_probability
            for p in out["parameters"]:
                p.setdefault("stops_finishing_low", False)
                p.setdefault("stops_finishing_high", False)
        return out


@dataclass(frozen=True)
class Threshold:
    """Answer of :func:`handover_threshold`: at ``threshold`` the optimum starts running ``subtask``
    autonomously (``None``: never within the format's range); ``plan`` is that optimum."""

    path: str
    subtask: str
    value: float
    threshold: float | None
    plan: tuple[str, ...] | None

    @property
    def change(self) -> float | None:
        return None if self.threshold is None else self.threshold - self.value

    def to_dict(self) -> dict:
        """The JSON of ``vaplan sensitivity --handover PATH --json``: ``path``, ``subtask``,
        ``value``, ``threshold`` and ``change`` (``null`` when no value in range hands it over),
        ``plan`` (the optimum at the threshold)."""
        return {"path": self.path, "subtask": self.subtask, "value": self.value, "threshold": self.threshold,
                "change": self.change, "plan": None if self.plan is None else list(self.plan)}


class _Probe:
    """Evaluates E_P(start) / E*(start) and directional derivatives with one parameter patched."""

    def __init__(self, task: Task):
        ct0 = compile_task(task)
        self.task = task
        self.index = ParamIndex(task, ct0)
        self.compiled = dataclasses.replace(ct0, mode_cost=ct0.mode_cost.copy(), group_const=ct0.group_const.copy(),
                                      out_p=ct0.out_p.copy())
        self.out_cost = self.index.out_cost.copy()
        self.fail = self.index.group_fail.copy()
        self.pred_ptr, self.pred_idx = predecessors(ct0)
        self.mark = np.zeros(ct0.n_nodes, np.int8)
        self.repeated = bool(repeated_subtasks(ct0))
        self.k = len(ct0.switchable)
        self.base: dict[bytes, np.ndarray] = {}
        self.zero = np.zeros(ct0.n_nodes)
        self.scratch_E = np.empty(ct0.n_nodes)
        self.scratch_D = np.zeros(ct0.n_nodes)
        self.relaxed_base = self._full(None)
        self.sw_nodes = np.flatnonzero(ct0.switch >= 0)

    # full evaluation at the unpatched values (E of a plan, or the relaxation)
    def _full(self, plan: np.ndarray | None) -> np.ndarray:
        n = self.compiled.n_nodes
        E = np.empty(n)
        D = np.zeros(n)
        p = np.zeros(self.k, np.int8) if plan is None else plan
        AK.eval_dir(self.compiled.arrays, p, 1 if plan is None else 0, np.arange(n, dtype=np.int64), E, D,
                    -1, -1, -1, 0.0, 1.0, self.compiled.start)
        return E

    def plan_base(self, plan: np.ndarray) -> np.ndarray:
        key = plan.tobytes()
        if key not in self.base:
            if len(self.base) > 64:
                self.base.clear()
            self.base[key] = self._full(plan)
        return self.base[key]

    def nodes(self, par: Param) -> np.ndarray:
        return AK.ancestors(self.pred_ptr, self.pred_idx, np.array([par.node], np.int64), self.mark)

    def patch(self, par: Param, theta: float):
        compiled = self.compiled
        if par.kind == COST:
            old = float(compiled.mode_cost[par.mode])
            compiled.mode_cost[par.mode] = theta
            return lambda: compiled.mode_cost.__setitem__(par.mode, old)
        g = par.group
        oldc = float(compiled.group_const[g])
        if par.kind == FAILURE:
            old = float(self.fail[g])
            self.fail[g] = theta
            arr, idx = self.fail, g
        elif par.kind == OUT_P:
            old = float(compiled.out_p[par.outcome])
            compiled.out_p[par.outcome] = theta
            arr, idx = compiled.out_p, par.outcome
        else:
            old = float(self.out_cost[par.outcome])
            self.out_cost[par.outcome] = theta
            arr, idx = self.out_cost, par.outcome
        compiled.group_const[g] = group_const(compiled.group_o0, compiled.out_p, self.out_cost, float(self.fail[g]), g)

        def restore():
            arr[idx] = old
            compiled.group_const[g] = oldc

        return restore

    def dconst(self, par: Param) -> float:
        compiled = self.compiled
        if par.kind == COST:
            return 0.0
        g = par.group
        o0, o1 = int(compiled.group_o0[g]), int(compiled.group_o0[g + 1])
        psum = float(compiled.out_p[o0:o1].sum())
        if par.kind == FAILURE:
            return missing_mass(psum)
        if par.kind == OUT_P:
            return float(self.out_cost[par.outcome]) - float(self.fail[g])
        return float(compiled.out_p[par.outcome])

    def _eval(self, par: Param, nodes: np.ndarray, theta: float, sdir: float, plan: np.ndarray | None):
        restore = self.patch(par, theta)
        try:
            base = self.relaxed_base if plan is None else self.plan_base(plan)
            k = int(np.searchsorted(nodes, self.compiled.start))
            if k >= nodes.shape[0] or nodes[k] != self.compiled.start:
                return float(base[self.compiled.start]), 0.0
            E, D = self.scratch_E, self.scratch_D
            np.copyto(E, base)
            pm = par.mode if par.kind == COST else -1
            pg = -1 if par.kind == COST else par.group
            po = par.outcome if par.kind == OUT_P else -1
            p = np.zeros(self.k, np.int8) if plan is None else plan
            v, d = AK.eval_dir(self.compiled.arrays, p, 1 if plan is None else 0, nodes, E, D, pm, pg, po,
                               self.dconst(par), sdir, self.compiled.start)
            D[nodes] = 0.0
            return float(v), float(d)
        finally:
            restore()

    def plan_value(self, par, nodes, theta, sdir, plan):
        return self._eval(par, nodes, theta, sdir, plan)

    def opt_value(self, par, nodes, theta, sdir):
        if not self.repeated:
            return self._eval(par, nodes, theta, sdir, None)
        plan = self.opt_plan(par, theta)
        return self._eval(par, nodes, theta, sdir, plan)

    def opt_plan(self, par: Param, theta: float) -> np.ndarray:
        restore = self.patch(par, theta)
        try:
            compiled = self.compiled
            if self.repeated:
                res = METHODS["branch_and_bound"](dataclasses.replace(compiled))
            else:
                res = METHODS["bellman"](dataclasses.replace(compiled))
            return compiled.plan_vector(res.autonomous)
        finally:
            restore()


def _range(probe: _Probe, par: Param, value: float) -> tuple[float, float]:
    if par.kind == OUT_P:
        compiled = probe.compiled
        g = par.group
        others = sum(float(compiled.out_p[o]) for o in range(int(compiled.group_o0[g]), int(compiled.group_o0[g + 1])) if o != par.outcome)
        return 0.0, max(value, 1.0 - others)
    return 0.0, math.inf


def _walk(probe: _Probe, par: Param, nodes: np.ndarray, plan: np.ndarray, theta0: float, sdir: float,
          bound: float) -> tuple[float, bool]:
    """Walk from ``theta0`` in direction ``sdir`` while ``plan`` stays optimal; returns (end, flipped)."""
    unbounded = math.isinf(bound)
    far = theta0 + sdir * UNBOUNDED_SPAN * max(1.0, abs(theta0)) if unbounded else bound
    end_value = math.inf if unbounded else bound

    def still_optimal_past(u: float) -> float | None:
        """A flip at ``u`` found from slopes or a Newton step may be a kink of the plan's own curve
        met a hair early (rounding): look just past it; the point to go on from, or None."""
        nu = u + sdir * NUDGE * max(1.0, abs(u))
        if (nu - far) * sdir > 0:
            return None
        A2, _ = probe.plan_value(par, nodes, nu, sdir, plan)
        E2, _ = probe.opt_value(par, nodes, nu, sdir)
        return nu if (A2 <= E2 or ties(A2, E2)) else None

    u = theta0
    for _ in range(MAX_STEPS):
        span = abs(far - u)
        if span <= 0.0:
            return end_value, False
        A, dA = probe.plan_value(par, nodes, u, sdir, plan)
        Eo, dE = probe.opt_value(par, nodes, u, sdir)
        if dA > dE and not ties(dA, dE) and abs(dA - dE) > 1e-12 * max(1.0, abs(A)):
            nu = still_optimal_past(u)
            if nu is None:
                return u, True
            u = nu
            continue
        w1 = span
        t = None
        for _ in range(MAX_STEPS):
            E1, d1 = probe.opt_value(par, nodes, u + sdir * w1, sdir)
            line = A + dA * w1
            if E1 >= line or ties(E1, line):
                t = w1
                break
            denom = dA - d1
            w = (E1 - d1 * w1 - A) / denom if denom > 0 else w1 / 2
            if w <= 1e-13 * max(1.0, abs(u)):  # the optimum leaves the line at once
                t = 0.0
                break
            if w >= w1:
                w = w1 / 2
            w1 = w
        if t is None:  # pragma: no cover - safety net
            return u, True
        if t >= span:
            return end_value, False
        nu = u + sdir * t
        if abs(nu - u) <= 1e-13 * max(1.0, abs(u)):
            nu = still_optimal_past(u)
            if nu is None:
                return u, True
        u = nu
    return u, True  # pragma: no cover


def sensitivity(task: Task, *, paths: list[str] | None = None) -> SensitivityResult | ModesSensitivityResult:
    """Optimality intervals of the exact optimum for every parameter (or the given ``paths``).

    Parameters
    ----------
    task : Task
    paths : list of str, optional
        Key paths as :meth:`vaplan.model.Task.parameters` names them; default all, in that order.

    Returns
    -------
    SensitivityResult or ModesSensitivityResult
        ``plan`` (the optimum's autonomous subtasks), ``optimal_level`` (VAP+, Alg. 3.1) and one
        :class:`ParamInterval` per parameter; see the module docstring for the exact definition.
        On a task with modes of its own: every level's and the optimum's slopes
        (:func:`vaplan.analysis._modes_sensitivity.modes_sensitivity`).

    Examples
    --------
    >>> import vaplan, pathlib
    >>> from vaplan.analysis import sensitivity
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> res = sensitivity(task)
    >>> p = res["nodes.track.autonomous.next[0].p"]
    >>> bool(p.low <= p.value <= p.high)
    True
    """
    if task.multimode:
        return modes_sensitivity(task, paths=paths)
    if _parametric.needs_loop_analysis(task):
        return _sensitivity_loops(task, paths)
    probe = _Probe(task)
    best = _optimum(task)
    plan = probe.compiled.plan_vector(best.autonomous)
    out = []
    for path in (probe.index.order if paths is None else paths):
        par = probe.index[path]
        value = probe.index.task.get(path)
        lo_b, hi_b = _range(probe, par, value)
        nodes = probe.nodes(par)
        if not np.any(nodes == probe.compiled.start):
            out.append(ParamInterval(path, value, lo_b, hi_b, False, False))
            continue
        hi, fh = _walk(probe, par, nodes, plan, value, 1.0, hi_b)
        lo, fl = _walk(probe, par, nodes, plan, value, -1.0, lo_b)
        out.append(ParamInterval(path, value, max(lo, lo_b), min(hi, hi_b), fl, fh))
    return SensitivityResult(best.autonomous, _levels(task).optimal_level, best.expected_cost, tuple(out),
                             getattr(best, "success_probability", None))


def _loop_setup(task: Task):
    loop_model = _parametric.build(task)
    params = _parametric.loop_params(task)
    per_subtask: dict[str, int] = {}
    for node in task.nodes.values():
        if node.switchable and node.subtask is not None:
            per_subtask[node.subtask] = per_subtask.get(node.subtask, 0) + 1
    repeated = any(c > 1 for c in per_subtask.values())
    return loop_model, params, repeated


def _loop_param(task: Task, params: dict, path: str):
    try:
        return params[path]
    except KeyError:
        task._locate(path)  # raises the core's PlanError naming what is wrong
        raise PlanError(f"{path}: not a parameter of this task") from None


def _plan_vec(loop_model, autonomous) -> np.ndarray:
    pos = {s: i for i, s in enumerate(loop_model.switchable)}
    v = np.zeros(len(loop_model.switchable), np.int8)
    for s in autonomous:
        if s in pos:
            v[pos[s]] = 1
    return v


def _sensitivity_loops(task: Task, paths: list[str] | None) -> SensitivityResult:
    """:func:`sensitivity` on a task with loops (module docstring, last paragraph)."""
    loop_model, params, repeated = _loop_setup(task)
    auto, plan = _loop_optimum(task, loop_model, repeated)
    e0, succ = _parametric.plan_value(compile_task(task), plan)
    level = _levels(task).optimal_level
    if not math.isfinite(e0):
        return SensitivityResult(auto, level, math.inf, (), succ, True)
    order = [p for p, _ in task.parameters() if p in params] if paths is None else list(paths)
    out = []
    for path in order:
        par = _loop_param(task, params, path)
        value = float(task.get(path))
        lo_b, hi_b = _parametric.param_range(task, par, value)
        hi, fh, ih = _parametric.interval_end(task, loop_model, par, value, plan, 1.0, hi_b, repeated)
        lo, fl, il = _parametric.interval_end(task, loop_model, par, value, plan, -1.0, lo_b, repeated)
        out.append(ParamInterval(path, value, max(lo, lo_b), min(hi, hi_b), fl, fh, il, ih))
    return SensitivityResult(auto, level, e0, tuple(out), succ, True)


def _loop_optimum(task: Task, loop_model, repeated: bool) -> tuple[tuple[str, ...], np.ndarray]:
    """The exact optimum's plan, checked on the loop model: :func:`vaplan.optimum`'s when it is
    optimal there (ties included), else the model's own (so the intervals are those of a plan that
    is optimal)."""
    best = _optimum(task)
    plan = _plan_vec(loop_model, best.autonomous)
    compiled = compile_task(task)
    mine = _parametric.best_plan(compiled, repeated)
    if mine is not None:
        e, _ = _parametric.plan_value(compiled, plan)
        e_star, _ = _parametric.plan_value(compiled, mine)
        if _parametric.cheaper(e_star, e):
            plan = mine
            return tuple(s for s, on in zip(loop_model.switchable, plan, strict=True) if on), plan
    return best.autonomous, plan


def handover_threshold(task: Task, path: str, *, subtask: str | None = None,
                       direction: int | None = None) -> Threshold:
    """How far must ``path`` move before the optimum runs ``subtask`` autonomously?

    Parameters
    ----------
    task : Task
        The task (acyclic or with loops).
    path : str
        A parameter path, e.g. ``nodes.grasp.autonomous.next[0].p`` (:meth:`Task.parameters`).
    subtask : str, optional
        The subtask to hand over; default the subtask of the parameter's node.
    direction : {+1, -1}, optional
        Which way the parameter moves; default "improving" in the robot's favour (below).

    Returns
    -------
    Threshold
        The value at which the optimum starts running the subtask autonomously (``threshold=None``
        when no value in the format's range does) and the optimum there.

    "How much must the robot's grasp success improve before the operator can hand it over?":
    ``handover_threshold(task, "nodes.grasp.autonomous.next[0].p")``. ``subtask`` defaults to the
    subtask of the parameter's node; ``direction`` to "improving" (see below).
    The walk follows the chain of optimal plans (each by :func:`sensitivity`'s exact method) until
    one runs the subtask autonomously, or the format's range ends (``threshold=None``).

    "Improving" is in the robot's favour: an autonomous module's ``p`` up or cost down, a manual
    module's ``p`` down or cost up (the operator slower or less sure hands the subtask over).
    """
    from vaplan.model._modes import refuse_several_modes

    refuse_several_modes(task, 'handover_threshold')
    if direction is None and ".manual." in path:
        direction = -1 if path.endswith(".p") else 1
    if _parametric.needs_loop_analysis(task):
        return _handover_loops(task, path, subtask, direction)
    probe = _Probe(task)
    par = probe.index[path]
    node = task.nodes[probe.compiled.ids[par.node]]
    subtask = subtask or node.subtask
    if subtask is None or subtask not in probe.compiled.switchable:
        raise PlanError(f"{path}: its node has no switchable subtask; name one with subtask=")
    sdir = float(direction if direction is not None else (1 if par.kind == OUT_P else -1))
    value = task.get(path)
    lo_b, hi_b = _range(probe, par, value)
    bound = hi_b if sdir > 0 else lo_b
    s_idx = probe.compiled.switchable.index(subtask)
    best = _optimum(task)
    plan = probe.compiled.plan_vector(best.autonomous)
    if plan[s_idx]:
        return Threshold(path, subtask, value, value, best.autonomous)
    nodes = probe.nodes(par)
    u = value
    for _ in range(MAX_STEPS):
        end, flipped = _walk(probe, par, nodes, plan, u, sdir, bound)
        if not flipped:
            return Threshold(path, subtask, value, None, None)
        step = 1e-9 * max(1.0, abs(end))
        nxt = end + sdir * step
        if (sdir > 0 and nxt > bound) or (sdir < 0 and nxt < bound):
            nxt = bound
        plan = probe.opt_plan(par, nxt)
        if plan[s_idx]:
            auto = tuple(s for s, on in zip(probe.compiled.switchable, plan, strict=True) if on)
            return Threshold(path, subtask, value, end, auto)
        u = nxt
    return Threshold(path, subtask, value, None, None)  # pragma: no cover


def _handover_loops(task: Task, path: str, subtask: str | None, direction: int | None) -> Threshold:
    """:func:`handover_threshold` on a task with loops: the same chain of optimal plans, each
    interval from the exact walk of :func:`_parametric.interval_end`."""
    loop_model, params, repeated = _loop_setup(task)
    par = _loop_param(task, params, path)
    subtask = subtask or task.nodes[par.node].subtask
    if subtask is None or subtask not in loop_model.switchable:
        raise PlanError(f"{path}: its node has no switchable subtask; name one with subtask=")
    sdir = float(direction if direction is not None else (1 if par.kind == "p" else -1))
    value = float(task.get(path))
    lo_b, hi_b = _parametric.param_range(task, par, value)
    bound = hi_b if sdir > 0 else lo_b
    s_idx = loop_model.switchable.index(subtask)
    plan: np.ndarray | None  # the optimal plan of each interval (best_plan: None when no plan finishes)
    auto, plan = _loop_optimum(task, loop_model, repeated)
    if plan[s_idx]:
        return Threshold(path, subtask, value, value, auto)
    u, t_u, lm_u = value, task, loop_model
    for _ in range(MAX_STEPS):
        end, flipped, _stops = _parametric.interval_end(t_u, lm_u, par, u, plan, sdir, bound, repeated)
        if not flipped:
            return Threshold(path, subtask, value, None, None)
        nxt = end + sdir * 1e-9 * max(1.0, abs(end))
        if (sdir > 0 and nxt > bound) or (sdir < 0 and nxt < bound):
            nxt = bound
        if nxt <= 0.0 and par.kind == "p":
            return Threshold(path, subtask, value, None, None)
        t_u = task.with_values({path: nxt})
        lm_u = _parametric.build(t_u)
        plan = _parametric.best_plan(compile_task(t_u), repeated)
        if plan is None:
            return Threshold(path, subtask, value, None, None)
        if plan[s_idx]:
            auto = tuple(s for s, on in zip(loop_model.switchable, plan, strict=True) if on)
            return Threshold(path, subtask, value, end, auto)
        u = nxt
    return Threshold(path, subtask, value, None, None)  # pragma: no cover


def flip_plans(task: Task, interval: ParamInterval) -> dict[str, tuple[str, ...] | None]:
    """The plans the optimum flips to just past each end of ``interval`` that is a flip.

    Parameters
    ----------
    task : Task
        The task the interval was computed on.
    interval : ParamInterval
        One parameter's optimality interval (:func:`sensitivity`).

    Returns
    -------
    dict
        ``{"low": plan, "high": plan}`` for the ends that flip: the exact optimum's autonomous
        subtasks with the parameter a small step past that end (the first of steps of 1e-7, 1e-5 and
        1e-3 relative that gives another plan; None if none does, e.g. a tie holds on).
    """
    best = set(_optimum(task).autonomous)
    out: dict[str, tuple[str, ...] | None] = {}
    for side, bound, sign, flips in (("low", interval.low, -1.0, interval.flips_low),
                                     ("high", interval.high, 1.0, interval.flips_high)):
        if not flips:
            continue
        out[side] = None
        for step in (1e-7, 1e-5, 1e-3):
            theta = bound + sign * step * max(1.0, abs(bound))
            try:
                moved = task.with_values({interval.path: theta})
            except PlanError:  # past the format's range
                break
            plan = _optimum(moved).autonomous
            if set(plan) != best:
                out[side] = tuple(plan)
                break
    return out


def tornado_plot(result: SensitivityResult | ModesSensitivityResult, *, top: int = 15, ax=None):
    """Tornado chart: for the ``top`` parameters that can flip the plan, the relative room
    ``(low - value)/|value|`` and ``(high - value)/|value|`` (capped at +-100 %), smallest first.

    Parameters
    ----------
    result : SensitivityResult or ModesSensitivityResult
        What :func:`sensitivity` returned (on a modes file: the optimum's intervals over every plan).
    top : int, default 15
        How many parameters to draw (the most sensitive first).
    ax : matplotlib Axes, optional
        Draw into these axes; a new figure otherwise.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn into.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result.ranking()[:top][::-1]
    if ax is None:
        fig, ax = plt.subplots(figsize=(8, 0.35 * max(len(rows), 3) + 1.2))
    else:
        fig = ax.figure
    for i, p in enumerate(rows):
        scale = max(abs(p.value), 1e-12)
        lo = max(-1.0, (p.low - p.value) / scale)
        hi = min(1.0, (p.high - p.value) / scale) if math.isfinite(p.high) else 1.0
        ax.barh(i, lo, color="#c0392b" if p.flips_low else "#bbbbbb")
        ax.barh(i, hi, color="#2471a3" if p.flips_high else "#bbbbbb")
    ax.set_yticks(range(len(rows)), [p.path for p in rows], fontsize=7)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlim(-1.05, 1.05)
    ax.set_xlabel("relative change keeping the optimal plan optimal (grey: range limit, not a flip)")
    ax.set_title("Sensitivity of the optimal plan (tornado)")
    fig.tight_layout()
    return fig


@register_warmup
def _warm_up() -> None:
    """The sensitivity of a fitted toy task (loads its compiled kernels)."""
    from vaplan.testing import toy_task

    sensitivity(toy_task("fitted"))
