"""The executive's observer hook: module started / finished, in order, never fatal."""

from __future__ import annotations

import pytest

import vaplan
from vaplan.errors import PlanError
from vaplan.runtime import RETRY, Executive, FixedPlan, Success

TASK = """
name: obs
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: g, p: 0.8}], failure_cost: 20},
      manual: {cost: 6, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


class Watcher:
    def __init__(self):
        self.seen = []

    def module_started(self, ctx):
        self.seen.append(("start", ctx.node, ctx.mode, ctx.retry))

    def module_finished(self, ctx, event):
        self.seen.append(("end", ctx.node, event["result"], event["next_node"]))


def _ex():
    ex = Executive(vaplan.loads_task(TASK), FixedPlan(["P1"]))
    tries = iter([RETRY, Success("g", 1.0)])
    ex.register("P1", autonomous=lambda c: Success("b", 1.0))
    ex.register("P2", manual=lambda c: next(tries))
    return ex


def test_observer_sees_every_module_start_and_finish_in_order():
    ex = _ex()
    w = Watcher()
    h = ex.add_observer(w)
    starts = []
    ex.add_observer(module_started=lambda ctx: starts.append(ex.recorder.trials[ctx.trial_id]["n_events"]))
    ex.run_trial(trial_id="t")
    assert w.seen == [("start", "a", "autonomous", 0), ("end", "a", "success", "b"),
                      ("start", "b", "manual", 0), ("end", "b", "retry", None),
                      ("start", "b", "manual", 1), ("end", "b", "success", "g")]
    assert starts == [0, 1, 2]  # called before the module runs, after the previous event was recorded
    ex.remove_observer(h)
    ex.run_trial(trial_id="u")  # removed: no more calls
    assert len(w.seen) == 6


def test_a_failing_observer_is_logged_and_the_trial_goes_on():
    ex = _ex()

    def boom(ctx):
        raise RuntimeError("display crashed")

    ex.add_observer(module_started=boom)
    r = ex.run_trial(trial_id="t")
    assert r.result == "success"
    errs = [g for g in ex.recorder.logs if g["kind"] == "observer-error"]
    assert len(errs) == 3 and "display crashed" in errs[0]["payload"]["error"]
    with pytest.raises(PlanError, match="needs module_started"):
        ex.add_observer(object())
