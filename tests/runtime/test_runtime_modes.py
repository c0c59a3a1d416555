"""The executive on a task with modes and contexts of its own: a modes plan (the nearest-degree rule
at run time) and the ContextAware policy (the classifier's context chosen once per trial)."""

from __future__ import annotations

import pytest

import vaplan
from vaplan.errors import PlanError
from vaplan.runtime import ContextAware, Executive, FixedPlan, Success

SCENES = """
name: detect and cover under glare
units: s
modes: {manual: 0, assisted: 0.5, autonomous: 1}
contexts:
  clear: {p: 0.7}
  glare:
    p: 0.3
    changes:
      nodes.a.autonomous.next[0].p: 0.4
start: a
subtasks: {P1: detect, P6: cover}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 20},
      manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P6, manual: {cost: 4, next: [{to: g, p: 1}]}, assisted: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def ok(to, d):
    return lambda ctx: Success(to, duration=d)


def executive(policy):
    task = vaplan.loads_task(SCENES)
    ex = Executive(task, policy)
    ex.register("P1", autonomous=ok("b", 1.0), manual=ok("b", 5.0))
    ex.register("P6", manual=ok("g", 4.0), assisted=ok("g", 2.0))
    return ex


def test_a_modes_plan_runs_each_node_at_its_mode_or_the_nearest():
    ex = executive(FixedPlan({"P1": "assisted", "P6": "autonomous"}))
    r = ex.run_trial(trial_id="t")
    # a offers manual and autonomous: assisted (0.5) is equally near both, manual is declared first;
    # b offers manual and assisted: autonomous (1) is nearest assisted
    assert [e["mode"] for e in ex.recorder.events] == ["manual", "assisted"]
    assert r.cost == 5 + 2
    assert ex.policy.plan == ("P6",)  # the subtasks at degree 1


def test_register_refuses_an_undeclared_mode():
    task = vaplan.loads_task(SCENES)
    ex = Executive(task, FixedPlan())
    with pytest.raises(PlanError, match="did you mean 'assisted'"):
        ex.register("P6", asisted=ok("g", 1.0))


def test_context_aware_runs_the_plan_of_the_classified_scene_once_per_trial():
    scenes = iter(["clear", "glare", "clear"])
    seen = []

    def classify(observation):
        seen.append(observation)
        return next(scenes)

    policy = ContextAware(classify, observe=lambda ex: ex.trial_id)
    ex = executive(policy)
    modes = []
    for i in range(3):
        ex.run_trial(trial_id=f"t{i}")
        modes.append([e["mode"] for e in ex.recorder.events[-2:]])
    assert modes == [["autonomous", "assisted"], ["manual", "assisted"], ["autonomous", "assisted"]]
    assert policy.history == ["clear", "glare", "clear"] and seen == ["t0", "t1", "t2"]
    assert policy.plans == {"clear": {"P1": "autonomous", "P6": "assisted"}, "glare": {"P1": "manual", "P6": "assisted"}}
    assert policy.describe()["context"] == "clear"


def test_context_aware_refuses_a_name_that_is_no_context():
    ex = executive(ContextAware(lambda obs: "fog"))
    with pytest.raises(PlanError, match="not a context with a plan"):
        ex.run_trial()
