"""Sensitivity of a task with more than two modes: the slope of every plan's expected cost.

The plans are the generalised ladder's levels (:func:`vaplan.planners.modes.mode_ladder`) and the
optimum over the modes (:func:`vaplan.planners.modes.mode_optimum`). For each plan and each
parameter of every declared mode (:meth:`vaplan.model.Task.parameters`), ``slope_low`` and
``slope_high`` are the left and right derivatives of the plan's E(start) in the parameter (a ``p``
moving alone, its group's failure mass absorbing the change). A parameter of a mode the plan does
not run at its node has slope 0. Under a fixed plan E is concave and piecewise linear in one
parameter (the groups are chosen per value), so the two one-sided slopes differ only at a kink.
The slopes are exact: one compiled directional pass over the plan's fixed view
(:func:`vaplan.model.fixed_view`). Tasks with loops are refused (E is not piecewise linear there).
Optimality intervals over several modes are not computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan.model import MANUAL, Task
from vaplan.model._modes import fixed_view, node_modes

__all__ = ["ParamSlope", "PlanSlopes", "ModesSensitivityResult", "modes_sensitivity"]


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
class ModesSensitivityResult:
    """The slopes of every level's plan and of the optimum; ``to_dict()`` is ``vaplan sensitivity --json``
    on a file with modes of its own."""

    plans: tuple[PlanSlopes, ...]
    optimal_level: int

    @property
    def optimum(self) -> PlanSlopes:
        return self.plans[-1]

    def to_dict(self) -> dict:
        return {"modes_plans": [p.to_dict() for p in self.plans], "optimal_level": self.optimal_level,
                "optimum": dict(self.optimum.modes)}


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


def modes_sensitivity(task: Task, *, paths: list[str] | None = None) -> ModesSensitivityResult:
    """The slopes of every level's plan and the optimum's E(start) in every parameter (module docstring).

    Parameters
    ----------
    task : Task
        A task with modes of its own, without loops.
    paths : list of str, optional
        Key paths as :meth:`vaplan.model.Task.parameters` names them; default all, in that order.

    Returns
    -------
    ModesSensitivityResult
        One :class:`PlanSlopes` per level, then the optimum's.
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
    return ModesSensitivityResult(tuple(plans), level)
