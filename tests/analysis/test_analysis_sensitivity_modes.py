"""Sensitivity on tasks with more than two modes: every level's and the optimum's slope in every
parameter of every declared mode, against a plain one-sided finite difference of the plan's E
re-evaluated with the parameter moved (``Task.with_values``, ``expected_cost(modes=...)``)."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings

import vaplan
from vaplan.analysis import sensitivity
from vaplan.analysis._modes_sensitivity import ModesSensitivityResult, modes_sensitivity
from vaplan.analysis.sensitivity import SensitivityResult
from vaplan.cli import main
from vaplan.errors import PlanError
from vaplan.planners.modes import mode_ladder, mode_optimum
from vaplan.testing import modes_tasks

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
H = 1e-6


def plan_e(task, plan) -> float:
    return vaplan.expected_cost(task, modes=plan).expected_cost


def moved(task, path, value):
    """The task with ``path`` at ``value``, or None when the format refuses that value."""
    try:
        return task.with_values({path: value})
    except PlanError:
        return None


def finite_difference(task, plan, path, value, side: float) -> float | None:
    """The one-sided derivative of the plan's E at ``value``, from difference quotients
    q(h) = (E(value + side h) - E(value)) / (side h): the step is halved until q(h) and q(h/2) agree
    (a larger step can straddle a kink, where the group a mode follows changes, or be too coarse near
    a pole of E, as loops make), then extrapolated to h -> 0 (Richardson, 2 q(h/2) - q(h)). None when
    value + side h is out of range or the quotients never settle."""
    e0 = plan_e(task, plan)
    if not math.isfinite(e0):
        return None

    def quotient(step: float) -> float | None:
        other = moved(task, path, value + side * step)
        e1 = None if other is None else plan_e(other, plan)
        return None if e1 is None or not math.isfinite(e1) else (e1 - e0) / (side * step)

    h = H * max(1.0, abs(value))
    q = quotient(h)
    for _ in range(10):
        half = quotient(h / 2)
        if q is None or half is None:
            return None
        if abs(q - half) <= 1e-6 * (1.0 + abs(half)):
            return 2.0 * half - q
        h, q = h / 2, half
    return None


def close(slope: float, fd: float) -> bool:
    return abs(slope - fd) <= 1e-4 * (1.0 + abs(slope))


def check(task):
    res = modes_sensitivity(task, intervals=False)  # the slopes (the intervals: their own tests)
    assert isinstance(res, ModesSensitivityResult)
    ladder = mode_ladder(task)
    assert [p.modes for p in res.plans[:-1]] == [dict(lv.modes) for lv in ladder]
    assert [p.name for p in res.plans] == [f"level {i}" for i in range(len(ladder))] + ["optimum"]
    assert res.optimum.modes == dict(mode_optimum(task)["modes"])
    paths = [p for p, _ in task.parameters()]
    checked = 0
    for plan in res.plans:
        assert [p.path for p in plan.parameters] == paths
        e = plan_e(task, plan.modes)
        assert plan.expected_cost == e or (math.isinf(e) and math.isinf(plan.expected_cost))
        if math.isinf(e):
            continue
        for ps in plan.parameters:
            assert ps.value == task.get(ps.path)
            for side, slope in ((1.0, ps.slope_high), (-1.0, ps.slope_low)):
                fd = finite_difference(task, plan.modes, ps.path, ps.value, side)
                if fd is not None:
                    assert close(slope, fd), (plan.name, ps.path, side, slope, fd)
                    checked += 1
    return checked


@SETTINGS
@given(modes_tasks(group_prob=0.3))
def test_every_plans_slopes_are_the_finite_differences(task):
    assert check(task) > 0


@SETTINGS
@given(modes_tasks(group_prob=0.3, loop_prob=0.25))
def test_every_plans_slopes_are_the_finite_differences_with_loops(task):
    check(task)


def test_a_mode_the_plan_does_not_run_has_slope_zero_and_the_run_one_its_own(examples_dir):
    task = vaplan.load_task(examples_dir / "disinfection_scenes.yaml")
    res = sensitivity(task, paths=["nodes.placement.assisted.cost", "nodes.placement.manual.cost"])
    by = {p.name: p for p in res.plans}
    for plan in res.plans:
        runs = vaplan.model.node_modes(task, plan.modes)["placement"]
        a, m = plan["nodes.placement.assisted.cost"], plan["nodes.placement.manual.cost"]
        assert (a.slope_high > 0) == (runs == "assisted") and (m.slope_high > 0) == (runs == "manual")
    assert by["optimum"].modes["P6"] == "assisted"


def test_two_mode_files_keep_their_optimality_intervals(examples_dir):
    task = vaplan.load_task(examples_dir / "disinfection.yaml")
    assert isinstance(sensitivity(task), SensitivityResult)


def test_the_cli_prints_the_slopes_and_their_json(capsys, examples_dir):
    f = str(examples_dir / "disinfection_scenes.yaml")
    assert main(["sensitivity", f, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    task = vaplan.load_task(f)
    res = sensitivity(task)
    assert doc == json.loads(json.dumps(res.to_dict()))
    assert doc["optimum"] == res.optimum.modes and len(doc["modes_plans"]) == len(res.plans)
    assert main(["sensitivity", f, "--top", "3"]) == 0
    out = capsys.readouterr().out
    assert "optimal plan (exact): P1=autonomous" in out and "level 0" in out and "optimum" in out


def test_a_bad_path_is_the_cores_one_line_error(examples_dir):
    task = vaplan.load_task(examples_dir / "disinfection_scenes.yaml")
    with pytest.raises(PlanError, match=r"^nodes\.placement\.asisted\.cost: no such node or mode"):
        sensitivity(task, paths=["nodes.placement.asisted.cost"])
