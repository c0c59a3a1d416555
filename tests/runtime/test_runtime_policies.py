"""Policies: fixed plan, VAP threshold (Alg. 2.1), VAP+ levels, adaptive / mixed initiative."""

from __future__ import annotations

import pathlib

import pytest

import vaplan
from vaplan.errors import PlanError
from vaplan.runtime import (
    Adaptive,
    Executive,
    FixedPlan,
    RecomputePlanner,
    ScriptedOperator,
    VapPlus,
    VapThreshold,
    modes_for_plan,
)
from vaplan.sim import SimulatedModules

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"

CHAIN = pathlib.Path(__file__).with_name("toy_chain.yaml").read_text()


def always_succeed(ctx):
    return ctx.successors[0]


def run(task, policy, **kw):
    ex = Executive(task, policy, **kw)
    for s in task.subtasks:
        ex.register(s, autonomous=always_succeed, manual=always_succeed)
    for nid, n in task.nodes.items():
        if n.kind == "fixed":
            ex.register(nid, fixed=always_succeed)
    return ex, ex.run_trial()


@pytest.mark.parametrize("name", ["disinfection", "bin_picking_uncluttered", "pick_and_place_vap"])
def test_vapplus_levels_run_the_ladder_plan(name):
    task = vaplan.load_task(EXAMPLES / f"{name}.yaml")
    ladder = vaplan.levels(task)
    for lv in ladder.levels:
        ex = Executive(task, VapPlus(lv.level), modules=SimulatedModules(task, seed=lv.level))
        r = ex.run_trial()
        assert r.level == lv.level and r.plan == lv.autonomous
        want = modes_for_plan(task, lv.autonomous)
        for e in ex.recorder.events:
            assert e["mode"] == want[e["node"]]
            assert e["level"] == lv.level and e["plan"] == ",".join(lv.autonomous)
    p = VapPlus("optimal")
    p.bind(task)
    assert p.level == ladder.optimal_level
    k = len(ladder.levels) - 1
    with pytest.raises(PlanError, match=rf"^level must be an integer in \[0, {k}\], got {k + 1}$"):
        VapPlus(k + 1).bind(task)
    with pytest.raises(PlanError, match=r"^level must be one of 'optimal', got 'optimum' \(did you mean 'optimal'\?\)$"):
        VapPlus("optimum").bind(task)
    p = VapPlus(float(k))  # an integral number (JSON) is the level
    p.bind(task)
    assert p.level == k and type(p.level) is int and p.plan == ladder.levels[k].autonomous


def test_vap_threshold_follows_operator_a_l_between_subtasks():
    """Alg. 2.1: before each subtask the operator may change A_L; the rank decides the module."""
    task = vaplan.load_task(EXAMPLES / "pick_and_place_vap.yaml")
    res = vaplan.vap(task)
    k = len(res.ranking)
    script = [k, None, 0, 1, None, 2, k, 0]
    op = ScriptedOperator(levels=list(script))
    ex, r = run(task, VapThreshold(1), operator=op)
    a_l = 1
    seen = 0
    for e in ex.recorder.events:
        n = task.nodes[e["node"]]
        if n.kind == "assignable":
            new = script[seen]
            seen += 1
            a_l = a_l if new is None else new
            assert e["mode"] == vaplan.select_module(res, task, e["node"], a_l)
            assert e["level"] == a_l
            assert e["plan"] == ",".join(s for s in task.subtasks if s in res.ranking[:a_l])
    assert seen > 1
    assert any(g["kind"] == "level" for g in ex.recorder.logs)
    with pytest.raises(PlanError, match=rf"^A_L must be an integer in \[0, {k}\], got {k + 1}$"):
        VapThreshold(k + 1).bind(task)
    with pytest.raises(PlanError, match=rf"^A_L must be an integer in \[0, {k}\], got True$"):
        VapThreshold(True).bind(task)
    ex, _ = run(task, VapThreshold(1), operator=ScriptedOperator(levels=[float(k)]))  # an operator's 2.0
    assert ex.policy.a_l == k and type(ex.policy.a_l) is int
    with pytest.raises(PlanError, match=rf"^A_L must be an integer in \[0, {k}\], got 1.5$"):
        run(task, VapThreshold(1), operator=ScriptedOperator(levels=[1.5]))


def test_fixed_plan_and_plain_modes():
    task = vaplan.loads_task(CHAIN)
    ex, r = run(task, FixedPlan(["P2"]))
    assert [e["mode"] for e in ex.recorder.events] == ["manual", "autonomous", "manual"]
    assert r.plan == ("P2",) and r.level is None


def _optimal_plan(task):
    return vaplan.levels(task).optimal.autonomous


BAD_P3 = {"nodes.c.autonomous.next[0].p": 0.05}


@pytest.mark.parametrize("planner", [None, RecomputePlanner])
def test_adaptive_replans_between_subtasks(planner):
    task = vaplan.loads_task(CHAIN)
    assert "P3" in _optimal_plan(task)
    pol = Adaptive(planner=planner)

    def sensing(ctx):  # P2's module learns that P3 will struggle (e.g. clutter seen)
        pol.update(BAD_P3)
        return ctx.successors[0]

    ex, r = run(task, pol)
    ex.register("P2", autonomous=sensing, manual=sensing)
    r = ex.run_trial()
    modes = {e["node"]: e["mode"] for e in ex.recorder.events if e["trial_id"] == r.trial_id}
    new_plan = _optimal_plan(task.with_values(BAD_P3))
    assert "P3" not in new_plan
    assert modes["c"] == "manual"
    last = [e for e in ex.recorder.events if e["trial_id"] == r.trial_id][-1]
    assert last["plan"] == ",".join(new_plan)
    assert pol.proposals[-1][1] == "applied"


@pytest.mark.parametrize("answer, on_timeout, applied, verdict", [
    (True, "decline", True, "approved"),
    (False, "apply", False, "declined"),
    (None, "apply", True, "timeout-applied"),
    (None, "decline", False, "timeout-declined"),
])
def test_mixed_initiative_proposals(answer, on_timeout, applied, verdict):
    task = vaplan.loads_task(CHAIN)
    op = ScriptedOperator(answers=[answer])
    pol = Adaptive(mixed_initiative=True, on_timeout=on_timeout, proposal_timeout=0.1,
                   estimator=lambda ex, node: BAD_P3 if node == "c" else None)
    ex, r = run(task, pol, operator=op)
    modes = {e["node"]: e["mode"] for e in ex.recorder.events}
    assert modes["c"] == ("manual" if applied else "autonomous")
    assert len(op.proposals) == 1
    prop = op.proposals[0]
    assert "P3" in prop.current_plan and "P3" not in prop.proposed_plan
    assert prop.proposed_cost < prop.current_cost
    assert prop.current_cost == pytest.approx(vaplan.expected_cost(task.with_values(BAD_P3), prop.current_plan).expected_cost)
    logged = [g for g in ex.recorder.logs if g["kind"] == "proposal"]
    assert logged[0]["payload"]["verdict"] == verdict


def test_adaptive_accepts_any_planner_with_the_protocol():
    task = vaplan.loads_task(CHAIN)
    calls = []

    class Mine(RecomputePlanner):
        def update(self, values):
            calls.append(dict(values))
            return super().update(values)

    pol = Adaptive(planner=Mine, target="optimum", estimator=lambda ex, node: BAD_P3 if node == "b" else None)
    ex, r = run(task, pol)
    assert calls == [BAD_P3]
    assert r.plan == vaplan.optimum(task.with_values(BAD_P3)).autonomous
    with pytest.raises(PlanError):
        Adaptive(on_timeout="maybe")
