"""The executive: outcomes, every failure path, hold/stop, groups, recording."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

import vaplan
from vaplan.errors import PlanError
from vaplan.runtime import (
    RETRY,
    Executive,
    FailureHandling,
    Fault,
    FixedPlan,
    MemoryRecorder,
    RecordingRobot,
    Retry,
    ScriptedOperator,
    Success,
    choose_groups,
    fault,
)

CHAIN = """
name: toy chain
units: s
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: b, p: 0.95}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.8}], failure_cost: 20},
      manual: {cost: 6, next: [{to: c, p: 0.9}], failure_cost: 20}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.7, cost: 0.5}], failure_cost: 30},
      manual: {cost: 4, next: [{to: g, p: 0.99}], failure_cost: 30}}
  g: {goal: true}
"""


@pytest.fixture
def chain():
    return vaplan.loads_task(CHAIN, source="chain.yaml")


class OrderedRecorder(MemoryRecorder):
    """A real MemoryRecorder that also notes, in a list shared with the robot, when events arrive."""

    def __init__(self, journal):
        super().__init__()
        self.journal = journal

    def add_event(self, event):
        self.journal.append(("event", event["node"], event["result"]))
        super().add_event(event)


class OrderedRobot(RecordingRobot):
    def __init__(self, journal):
        super().__init__()
        self.journal = journal

    def hold(self):
        self.journal.append(("hold",))
        super().hold()


def ok(to, d=1.0):
    return lambda ctx: Success(to, duration=d)


def toy(chain, policy=None, **kw):
    ex = Executive(chain, policy or FixedPlan(["P1", "P2", "P3"]), **kw)
    ex.register("P1", autonomous=ok("b", 2.0), manual=ok("b", 5.0))
    ex.register("P2", autonomous=ok("c", 3.0), manual=ok("c", 6.0))
    ex.register("P3", autonomous=ok("g", 1.0), manual=ok("g", 4.0))
    return ex


def test_success_records_every_column(chain):
    ex = toy(chain, FixedPlan(["P1", "P3"]))
    r = ex.run_trial(operator_id="ana", condition="c1", trial_index=2, trial_id="t1")
    assert (r.status, r.result, r.node, r.n_events) == ("finished", "success", "g", 3)
    assert r.cost == pytest.approx(2 + 6 + 1 + 0.5)  # durations + outcome cost of c -> g
    ev = ex.recorder.events
    assert [e["mode"] for e in ev] == ["autonomous", "manual", "autonomous"]
    assert [e["next_node"] for e in ev] == ["b", "c", "g"]
    for e in ev:
        assert e["trial_id"] == "t1" and e["operator"] == "ana" and e["condition"] == "c1"
        assert e["trial_index"] == 2 and e["plan"] == "P1,P3" and e["policy"] == "fixed"
        assert e["mono_end"] >= e["mono_start"] and e["wall_end"] >= e["wall_start"]
        assert e["result"] == "success"
    assert [e["end"] - e["start"] for e in ev] == pytest.approx([2, 6, 1])
    assert all(ev[i]["end"] == ev[i + 1]["start"] for i in range(2))
    trial = ex.recorder.trials["t1"]
    assert trial["status"] == "finished" and trial["result"] == "success" and trial["n_events"] == 3


def test_string_outcome_and_measured_duration(chain):
    ex = Executive(chain, FixedPlan([]))

    def slow(ctx):
        time.sleep(0.05)
        return ctx.successors[0]

    ex.register("P1", manual=slow).register("P2", manual=slow).register("P3", manual=slow)
    t0 = time.monotonic()
    r = ex.run_trial()
    wall = time.monotonic() - t0
    assert r.result == "success"
    durs = [e["end"] - e["start"] for e in ex.recorder.events]
    # measured, not the file's costs (5, 6, 4): each at least its sleep, together within the trial
    assert all(d >= 0.045 for d in durs) and sum(durs) <= wall


def test_exception_is_a_fault_after_hold(chain):
    journal = []
    ex = toy(chain, robot=OrderedRobot(journal), recorder=OrderedRecorder(journal))

    def boom(ctx):
        raise RuntimeError("gripper jammed")

    ex.register("P2", autonomous=boom)
    r = ex.run_trial()
    assert r.result == "fault" and r.node == "b"
    last = ex.recorder.events[-1]
    assert last["result"] == "fault" and "RuntimeError: gripper jammed" in last["reason"]
    assert last["failure_cost"] == 20
    assert r.cost == pytest.approx(2 + (last["end"] - last["start"]) + 20)
    assert journal.index(("hold",)) < journal.index(("event", "b", "fault"))


def test_sync_timeout(chain):
    journal = []
    ex = toy(chain, robot=OrderedRobot(journal), recorder=OrderedRecorder(journal))
    release, returned = threading.Event(), threading.Event()

    def blocked(ctx):
        release.wait(30)
        returned.set()
        return "b"

    ex.register("P1", autonomous=blocked, timeout=0.1)
    r = ex.run_trial()
    assert not returned.is_set()  # the trial ended without waiting for the module
    release.set()
    assert r.result == "fault"
    assert ex.recorder.events[0]["reason"] == "timeout after 0.1 s"
    assert journal[:2] == [("hold",), ("event", "a", "fault")]


def test_async_modules_and_timeout(chain):
    ex = toy(chain)

    async def fine(ctx):
        await asyncio.sleep(0.01)
        return Success("c")

    finished = []

    async def stuck(ctx):
        await asyncio.sleep(10)
        finished.append(True)

    ex.register("P2", autonomous=fine)
    r = ex.run_trial()
    assert r.result == "success"
    ex.register("P3", autonomous=stuck, timeout=0.1)
    robot = RecordingRobot()
    ex.robot = robot
    r = ex.run_trial()
    assert not finished  # the trial ended without waiting for the coroutine
    assert r.result == "fault" and ex.recorder.events[-1]["reason"] == "timeout after 0.1 s"
    assert robot.calls == ["hold"]
    ex.close()


def test_executive_default_timeout_applies(chain):
    ex = toy(chain, timeout=0.05)
    ex.register("P1", autonomous=lambda ctx: time.sleep(1) or "b")
    assert ex.run_trial().result == "fault"


def test_retry_reruns_the_module(chain):
    ex = toy(chain)
    script = iter([RETRY, Retry("slipped", 0.5), Success("b", 2.0)])
    ex.register("P1", autonomous=lambda ctx: next(script))
    r = ex.run_trial()
    ev = ex.recorder.events
    assert [e["result"] for e in ev[:3]] == ["retry", "retry", "success"]
    assert ev[1]["reason"] == "slipped"
    assert r.result == "success"


def test_retry_cap_becomes_fault(chain):
    ex = toy(chain, failure=FailureHandling(max_retries=2))
    ex.register("P1", autonomous=lambda ctx: Retry(duration=0.1))
    r = ex.run_trial()
    assert [e["result"] for e in ex.recorder.events] == ["retry", "retry", "fault"]
    assert ex.recorder.events[-1]["reason"] == "more than 2 retries"
    assert r.result == "fault"


def test_fault_ends_trial_by_default(chain):
    ex = toy(chain)
    ex.register("P2", autonomous=lambda ctx: fault("dropped", duration=1.5))
    r = ex.run_trial()
    assert r.result == "fault" and r.n_events == 2
    assert r.cost == pytest.approx(2 + 1.5 + 20)
    assert ex.recorder.events[-1]["reason"] == "dropped"


def test_reset_restarts_from_start_with_cap(chain):
    ex = toy(chain, failure=FailureHandling(on_fault="reset", max_attempts=3))
    outcomes = iter([Fault("collision", 1.0), Success("c", 3.0)])
    ex.register("P2", autonomous=lambda ctx: next(outcomes))
    r = ex.run_trial()
    ev = ex.recorder.events
    assert [(e["node"], e["attempt"], e["result"]) for e in ev] == [
        ("a", 1, "success"), ("b", 1, "fault"), ("a", 2, "success"), ("b", 2, "success"), ("c", 2, "success")]
    assert ev[1]["failure_cost"] is None  # the re-run's time stands in for the loss
    assert r.result == "success" and r.attempts == 2
    assert r.cost == pytest.approx(2 + 1 + 2 + 3 + 1 + 0.5)
    # always failing: three attempts, then the trial ends charged the failure cost
    ex.register("P2", autonomous=lambda ctx: Fault("collision", 1.0))
    r = ex.run_trial()
    assert r.result == "fault" and r.attempts == 3
    faults = [e for e in ex.recorder.events if e["trial_id"] == r.trial_id and e["result"] == "fault"]
    assert len(faults) == 3 and faults[-1]["failure_cost"] == 20


def test_fault_hands_over_to_operator(chain):
    ex = toy(chain, failure=FailureHandling(on_fault="operator", max_attempts=1))
    ex.register("P2", autonomous=lambda ctx: Fault("tracking lost", 1.0))
    r = ex.run_trial()
    ev = ex.recorder.events
    assert [(e["node"], e["mode"], e["result"]) for e in ev] == [
        ("a", "autonomous", "success"), ("b", "autonomous", "fault"), ("b", "manual", "success"),
        ("c", "autonomous", "success")]
    assert r.result == "success"
    ex.register("P2", manual=lambda ctx: Fault("operator failed too", 1.0))
    r = ex.run_trial()
    assert r.result == "fault"
    assert [e["mode"] for e in ex.recorder.events if e["trial_id"] == r.trial_id][-2:] == ["autonomous", "manual"]


@pytest.mark.parametrize("bad, reason", [
    (lambda ctx: "zz", "module returned 'zz', not a successor of 'a'"),
    (lambda ctx: 42, "module returned int"),
])
def test_bad_module_answers_are_faults(chain, bad, reason):
    ex = toy(chain)
    robot = RecordingRobot()
    ex.robot = robot
    ex.register("P1", autonomous=bad)
    assert ex.run_trial().result == "fault"
    assert reason in ex.recorder.events[0]["reason"]
    assert robot.calls == ["hold"]


def test_missing_module_is_a_recorded_fault(chain):
    ex = Executive(chain, FixedPlan(["P1"]))
    ex.register("P1", autonomous=ok("b"))
    r = ex.run_trial()
    assert r.result == "fault"
    assert ex.recorder.events[-1]["reason"] == "no manual module registered for node 'b'"


def test_register_errors(chain):
    ex = Executive(chain, FixedPlan([]))
    with pytest.raises(PlanError, match="neither a subtask nor a node"):
        ex.register("P9", manual=ok("b"))
    with pytest.raises(PlanError, match="must be callable"):
        ex.register("P1", manual="not a function")
    with pytest.raises(PlanError, match="on_fault"):
        FailureHandling(on_fault="explode")
    with pytest.raises(PlanError, match="unknown subtask"):
        Executive(chain, FixedPlan(["P7"]))


def test_node_registration_overrides_subtask(chain):
    ex = toy(chain)
    ex.register("b", autonomous=lambda ctx: Fault("node-level module ran"))
    ex.run_trial()
    assert ex.recorder.events[-1]["reason"] == "node-level module ran"


def test_hold_then_resume_from_operator(chain):
    op = ScriptedOperator(commands=[None, "hold", None, None, "resume"])
    robot = RecordingRobot()
    ex = toy(chain, operator=op, robot=robot)
    r = ex.run_trial(trial_id="h")
    assert r.result == "success"
    assert robot.calls == ["hold", "resume"]
    assert [g["kind"] for g in ex.recorder.logs] == ["hold", "resume"]


def test_hold_from_another_thread_blocks_the_next_module(chain):
    journal = []
    robot = OrderedRobot(journal)
    ex = toy(chain, robot=robot, recorder=OrderedRecorder(journal))
    resumed = threading.Event()
    resumed_at_p2 = []

    def release():
        resumed.set()
        ex.resume()

    def p1(ctx):
        ctx.executive.hold()  # e.g. the web console's hold button, mid-module
        threading.Timer(0.3, release).start()
        journal.append(("module returns",))
        return Success("b", 1.0)

    def p2(ctx):
        resumed_at_p2.append(resumed.is_set())
        return Success("c", 1.0)

    ex.register("P1", autonomous=p1).register("P2", autonomous=p2)
    r = ex.run_trial()
    assert r.result == "success"
    assert resumed_at_p2 == [True]  # P2 began only once resumed
    assert journal[0] == ("hold",) and journal[1] == ("module returns",)


def test_stop_ends_trial_without_failure_cost(chain):
    robot = RecordingRobot()
    ex = toy(chain, operator=ScriptedOperator(commands=[None, "stop"]), robot=robot)
    r = ex.run_trial()
    assert (r.status, r.result, r.node) == ("stopped", "stopped", "b")
    assert robot.calls == ["hold"]
    assert ex.recorder.trials[r.trial_id]["status"] == "stopped"
    assert r.cost == pytest.approx(2.0)


def test_stop_cancels_a_running_async_module(chain):
    ex = toy(chain)
    cancelled = []
    started = threading.Event()

    async def long(ctx):
        started.set()
        try:
            await asyncio.sleep(10)
        except asyncio.CancelledError:
            cancelled.append(True)
            raise

    ex.register("P2", autonomous=long)
    threading.Thread(target=lambda: started.wait(30) and ex.stop(), daemon=True).start()  # stop while P2 runs
    r = ex.run_trial()
    assert r.status == "stopped" and cancelled == [True]
    assert ex.recorder.events[-1]["reason"] == "stopped by operator"
    ex.close()


GROUPED = """
name: grouped
start: a
subtasks: {P1: approach}
nodes:
  a:
    subtask: P1
    autonomous:
      cost: 1
      groups:
        - {next: [{to: g, p: 0.5}], failure_cost: 100}
        - {next: [{to: b, p: 0.9}], failure_cost: 5}
    manual: {cost: 10, next: [{to: g, p: 1}]}
  b: {fixed: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_models_i_ii_follow_the_cheapest_group():
    task = vaplan.loads_task(GROUPED)
    seen = []
    ex = Executive(task, FixedPlan(["P1"]))
    ex.register("P1", autonomous=lambda ctx: seen.append((ctx.group, ctx.successors)) or ctx.successors[0])
    ex.register("b", fixed=lambda ctx: "g")
    r = ex.run_trial()
    assert seen == [(1, ("b",))]
    assert [e["group_index"] for e in ex.recorder.events] == [1, 0]
    assert r.result == "success"
    # against a plain computation of the group values from the reference engine
    from vaplan.engine.reference import reference_expected_costs

    E = reference_expected_costs(task, ["P1"])
    vals = [sum(o.p * (o.cost + E[o.to]) for o in g.outcomes) + g.failure_probability * g.failure_cost
            for g in task.nodes["a"].modes["autonomous"].groups]
    assert choose_groups(task, ("P1",))[("a", "autonomous")] == vals.index(min(vals))


def test_features_are_recorded(chain):
    ex = toy(chain)

    def sensing(ctx):
        ctx.features["depth"] = 0.41
        return "b"

    ex.register("P1", autonomous=sensing)
    ex.run_trial()
    assert ex.recorder.events[0]["features"] == {"depth": 0.41}
    assert ex.recorder.events[1]["features"] is None


def test_arun_trial_inside_a_loop(chain):
    ex = toy(chain)
    r = asyncio.run(ex.arun_trial(trial_id="x"))
    assert r.result == "success" and r.trial_id == "x"


def test_a_module_sees_the_stop_through_executive_stopping(chain):
    """A long-running module ends on ``stop`` by reading ``ctx.executive.stopping``; the next trial
    starts with it cleared."""
    ex = toy(chain)
    seen = []

    def until_stopped(ctx):
        seen.append(ctx.executive.stopping)
        ctx.executive.stop()  # what the console or a ROS topic does from another thread
        seen.append(ctx.executive.stopping)
        return Fault("stopped by operator")

    ex.register("P2", autonomous=until_stopped)
    r = ex.run_trial()
    assert (r.status, r.node, seen) == ("stopped", "b", [False, True])
    assert ex.stopping  # in force until the next trial begins
    ex.register("P2", autonomous=ok("c", 3.0))
    assert ex.run_trial().result == "success" and not ex.stopping


def test_provider_is_the_module_provider_given():
    task = vaplan.loads_task(CHAIN, source="chain.yaml")
    from vaplan.sim import SimulatedModules

    provider = SimulatedModules(task, seed=1)
    assert Executive(task, FixedPlan([]), modules=provider).provider is provider
    mapped = Executive(task, FixedPlan([]), modules={("P1", "manual"): ok("b")})
    assert mapped.provider is None and Executive(task, FixedPlan([])).provider is None
