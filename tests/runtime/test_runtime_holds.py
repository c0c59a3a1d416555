"""Time held is not module time: a real hold during a manual module becomes hold rows in the journal,
the trial store and ``trials export``, and neither the module's duration nor the fit counts it."""

from __future__ import annotations

import csv
import threading
import time

import pytest

import vaplan
from support import wait_until
from vaplan.cli import main
from vaplan.data import HOLD, fit, open_store
from vaplan.runtime import Executive, FixedPlan, Success, open_recorder

CHAIN = """
name: held chain
units: s
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: b, p: 0.95}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: g, p: 0.8}], failure_cost: 20},
      manual: {cost: 6, next: [{to: g, p: 0.9}], failure_cost: 20}}
  g: {goal: true}
"""
HELD = 0.4  # seconds the test holds


@pytest.fixture
def chain():
    return vaplan.loads_task(CHAIN, source="held.yaml")


class Person:
    """A manual module that takes as long as the test says (its duration is measured by the
    executive): ``release()`` ends it."""

    def __init__(self):
        self.started = threading.Event()
        self.done = threading.Event()

    def __call__(self, ctx):
        self.started.set()
        self.done.wait(20)
        return ctx.successors[0]


def _holding_run(ex, person, *, resume_after_module=False):
    """Run a trial in a thread; during the manual module hold for HELD s, resume, release the
    module (or release first and resume later, when ``resume_after_module``). Returns the result
    and the wall seconds between hold and resume as the test measured them."""
    out = {}
    th = threading.Thread(target=lambda: out.setdefault("r", ex.run_trial(trial_id="t1", operator_id="ana")))
    th.start()
    assert person.started.wait(10)
    t0 = time.monotonic()
    ex.command("hold", reason="console disconnected")
    time.sleep(HELD)  # the time held is what is under test
    if resume_after_module:
        person.done.set()
        wait_until(lambda: any(e["node"] == "a" and e["mode"] == "manual" for e in _events(ex)), what="a recorded")
        time.sleep(0.1)  # still held, now between modules
    t1 = time.monotonic()
    ex.command("resume")
    person.done.set()
    th.join(20)
    return out["r"], t1 - t0


def _events(ex):
    rec = ex.recorder
    return rec.events() if callable(rec.events) else rec.events


def test_a_hold_during_a_manual_module_is_its_own_event(chain, tmp_path):
    store = str(tmp_path / "trials.db")
    rec = open_recorder(store)
    person = Person()
    ex = Executive(chain, FixedPlan(["P2"]), recorder=rec)
    ex.register("P1", manual=person).register("P2", autonomous=lambda ctx: Success("g", duration=3.0))
    t_start = time.monotonic()
    r, held_wall = _holding_run(ex, person)
    total = time.monotonic() - t_start
    assert r.result == "success"
    ev = rec.events("t1")
    assert [(e["node"], e["mode"]) for e in ev] == [("a", "manual"), ("a", HOLD), ("b", "autonomous")]
    manual, hold, auto = ev
    held = hold["end"] - hold["start"]
    assert HELD <= held <= held_wall + 0.05
    assert hold["mono_end"] - hold["mono_start"] == pytest.approx(held)
    assert hold["reason"] == "console disconnected" and hold["result"] == "success" and hold["next_node"] is None
    # the module's duration is its wall time minus the time held, and the trial cost leaves the hold out
    wall = manual["mono_end"] - manual["mono_start"]
    assert manual["end"] - manual["start"] == pytest.approx(wall - held, abs=1e-6)
    assert wall - held < total - HELD
    assert r.cost == pytest.approx((manual["end"] - manual["start"]) + 3.0)
    # the timeline: the hold row right after the execution it interrupted, then the next node
    assert manual["end"] == hold["start"] and hold["end"] == auto["start"]
    assert r.n_events == 3 and rec.trials()[0]["n_events"] == 3
    assert [g["kind"] for g in rec.logs("t1")][:2] == ["hold", "resume"]
    rec.close()
    # the trial store has it (forwarded), trials export carries it, the fit does not count it
    with open_store(store) as st:
        table = st.events()
        assert table.column("mode").to_pylist() == ["manual", HOLD, "autonomous"]
        fitted = fit(chain, table, min_n=1, warn=False)
        a = next(m for m in fitted.modes if m.path == "nodes.a.manual")
        assert a.n == 1 and a.cost == pytest.approx(manual["end"] - manual["start"])
    out = tmp_path / "out.csv"
    assert main(["trials", "export", "--store", store, "-o", str(out)]) == 0
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(x["node"], x["mode"]) for x in rows] == [("a", "manual"), ("a", HOLD), ("b", "autonomous")]
    assert float(rows[1]["end"]) - float(rows[1]["start"]) == pytest.approx(held)
    # and reads back into a store, checked against the task
    task_file = tmp_path / "held.yaml"
    task_file.write_text(CHAIN)
    again = str(tmp_path / "again.db")
    assert main(["trials", "import", str(out), "--store", again, "--task", str(task_file), "--strict"]) == 0
    with open_store(again) as st:
        assert st.events().column("mode").to_pylist().count(HOLD) == 1


def test_a_hold_that_outlasts_the_module_is_split_at_its_end(chain):
    person = Person()
    ex = Executive(chain, FixedPlan(["P2"]))
    ex.register("P1", manual=person).register("P2", autonomous=lambda ctx: Success("g", duration=3.0))
    r, held_wall = _holding_run(ex, person, resume_after_module=True)
    assert r.result == "success"
    ev = ex.recorder.events
    assert [(e["node"], e["mode"]) for e in ev] == [("a", "manual"), ("a", HOLD), ("b", HOLD), ("b", "autonomous")]
    during, before = ev[1], ev[2]
    held = (during["end"] - during["start"]) + (before["end"] - before["start"])
    assert HELD <= held <= held_wall + 0.05
    assert during["mono_end"] == pytest.approx(ev[0]["mono_end"])  # cut where the module ended
    assert before["end"] - before["start"] >= 0.1  # the wait before b ran
    assert r.cost == pytest.approx((ev[0]["end"] - ev[0]["start"]) + 3.0)


def test_a_reported_duration_is_module_time(chain):
    # a module that reports its duration (a simulated clock that stops while the robot holds) keeps it
    person = Person()

    def timed(ctx):
        person(ctx)
        return Success("b", duration=5.0)

    ex = Executive(chain, FixedPlan(["P2"]))
    ex.register("P1", manual=timed).register("P2", autonomous=lambda ctx: Success("g", duration=3.0))
    r, _ = _holding_run(ex, person)
    ev = ex.recorder.events
    assert ev[0]["end"] - ev[0]["start"] == 5.0 and ev[1]["mode"] == HOLD
    assert r.cost == pytest.approx(8.0)
