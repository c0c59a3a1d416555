"""The executive on task graphs with loops: failure transitions, loops through successors, attempt
caps, recovery modules, and the simulated mean against the engine's E on random cyclic tasks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.runtime import Executive, FailureHandling, Fault, FixedPlan, MemoryRecorder, Success
from vaplan.sim import PolicySpec, simulate

RESTART = """
name: restart chain
units: s
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 1, failure_to: a},
      manual: {cost: 5, next: [{to: b, p: 0.95}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.8}], failure_cost: 4, failure_to: a},
      manual: {cost: 6, next: [{to: c, p: 0.9}], failure_cost: 20}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.6, cost: 0.5}, {to: b, p: 0.3}], failure_cost: 30},
      manual: {cost: 4, next: [{to: g, p: 0.99}], failure_cost: 30}}
  g: {goal: true}
"""

AUTO = ["P1", "P2", "P3"]


@pytest.fixture
def task():
    return vaplan.loads_task(RESTART, source="restart.yaml")


def scripted(*answers):
    it = iter(answers)
    return lambda ctx: next(it)


def run(task, failure=None, **modules):
    ex = Executive(task, FixedPlan(AUTO), recorder=MemoryRecorder(), failure=failure)
    for key, fn in modules.items():
        if isinstance(fn, dict):
            ex.register(key, **fn)
        else:
            ex.register(key, autonomous=fn)
    return ex, ex.run_trial()


def test_a_failure_transition_restarts_and_pays_its_failure_cost(task):
    seen = []

    def b(ctx):
        seen.append((ctx.visit, ctx.attempt))
        return Fault("dropped", 1.0) if ctx.visit == 1 else Success("c", 3.0)

    ex, r = run(task, P1=lambda ctx: Success("b", 2.0), P2=b, P3=lambda ctx: Success("g", 1.0))
    ev = ex.recorder.events
    assert [(e["node"], e["result"], e["failure_cost"]) for e in ev] == [
        ("a", "success", None), ("b", "fault", 4), ("a", "success", None), ("b", "success", None),
        ("c", "success", None)]
    assert r.result == "success" and r.attempts == 2 and r.failures == 1
    assert dict(r.visits) == {"a": 2, "b": 2, "c": 1}
    assert seen == [(1, 1), (2, 2)]
    assert r.cost == pytest.approx(2 + 1 + 4 + 2 + 3 + 1 + 0.5)
    assert [g["kind"] for g in ex.recorder.logs] == ["failure-transition"]
    assert ex.recorder.logs[0]["payload"]["to"] == "a"


def test_an_outcome_back_to_an_earlier_node_is_followed(task):
    ex, r = run(task, P1=lambda ctx: Success("b", 2.0), P2=lambda ctx: Success("c", 3.0),
                P3=scripted(Success("b", 1.0), Success("g", 1.0)))
    assert [e["node"] for e in ex.recorder.events] == ["a", "b", "c", "b", "c"]
    assert r.result == "success" and r.failures == 0 and dict(r.visits) == {"a": 1, "b": 2, "c": 2}


def test_the_failure_transition_cap_aborts_with_its_reason(task):
    ex, r = run(task, FailureHandling(max_failures=3), P1=lambda ctx: Fault("nothing found", 2.0))
    ev = ex.recorder.events
    assert [e["result"] for e in ev] == ["fault"] * 4
    assert r.result == "aborted" and r.status == "finished" and r.failures == 3
    assert "attempt cap: 3 failure transitions" in ev[-1]["reason"] and ev[-1]["reason"].startswith("nothing found")
    assert r.reason == ev[-1]["reason"]
    assert r.cost == pytest.approx(4 * (2 + 1))  # every fault paid its failure cost, the abort too
    assert ex.recorder.trials[r.trial_id]["result"] == "aborted"
    assert [g["kind"] for g in ex.recorder.logs][-1] == "abort"


def test_the_visit_cap_stops_a_loop_through_successors(task):
    ex, r = run(task, FailureHandling(max_visits=2), P1=lambda ctx: Success("b", 2.0),
                P2=lambda ctx: Success("c", 3.0), P3=lambda ctx: Success("b", 1.0))
    ev = ex.recorder.events
    assert [e["node"] for e in ev] == ["a", "b", "c", "b", "c"]
    assert r.result == "aborted" and "node 'b' already ran 2 times" in ev[-1]["reason"]
    assert ev[-1]["result"] == "success" and r.node == "c"


def test_terminal_failures_still_end_the_trial(task):
    ex, r = run(task, P1=lambda ctx: Success("b", 2.0), P2=lambda ctx: Success("c", 3.0),
                P3=lambda ctx: Fault("collision", 1.0))
    assert r.result == "fault" and r.cost == pytest.approx(2 + 3 + 1 + 30)
    assert ex.recorder.events[-1]["failure_cost"] == 30


def test_a_recovery_module_is_measured_instead_of_the_failure_cost(task):
    ex, r = run(task, P1=lambda ctx: Success("b", 2.0),
                P2={"autonomous": scripted(Fault("dropped", 1.0), Success("c", 3.0)),
                    "recovery": lambda ctx: Success("", 2.5)},
                P3=lambda ctx: Success("g", 1.0))
    ev = ex.recorder.events
    assert [(e["node"], e["mode"], e["result"]) for e in ev][:3] == [
        ("a", "autonomous", "success"), ("b", "autonomous", "fault"), ("b", "recovery", "success")]
    assert ev[1]["failure_cost"] is None and ev[2]["next_node"] is None
    assert r.result == "success" and r.cost == pytest.approx(2 + 1 + 2.5 + 2 + 3 + 1 + 0.5)
    # a recovery that fails ends the trial
    ex.register("P2", autonomous=lambda ctx: Fault("dropped", 1.0), recovery=lambda ctx: Fault("arm stuck", 1.0))
    r = ex.run_trial()
    assert r.result == "fault" and r.reason == "recovery failed: arm stuck"
    assert ex.recorder.events[-1]["mode"] == "recovery" and ex.recorder.events[-1]["result"] == "fault"


@pytest.mark.parametrize("kw, msg", [({"max_failures": -1}, "max_failures"), ({"max_visits": 0}, "max_visits"),
                                     ({"max_visits": True}, "max_visits")])
def test_bad_caps_are_refused(kw, msg):
    with pytest.raises(vaplan.errors.PlanError, match=msg):
        FailureHandling(**kw)


def test_caps_message_and_integral_numbers():
    with pytest.raises(vaplan.errors.PlanError, match=r"^max_visits must be an integer >= 1 or None, got True$"):
        FailureHandling(max_visits=True)
    caps = FailureHandling(max_attempts=2.0, max_retries=None)  # a JSON number
    assert caps.max_attempts == 2 and type(caps.max_attempts) is int and caps.max_retries is None


GEOMETRIC = """
name: geometric restart
start: a
subtasks: {P1: try}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: g, p: 0.25}], failure_to: a},
      manual: {cost: 9, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_geometric_restart_converges_to_c_over_p():
    task = vaplan.loads_task(GEOMETRIC)
    r = simulate(task, PolicySpec("plan", ("P1",)), trials=4000, seed=3, workers=1, duration="exponential")
    assert r.predicted == pytest.approx(2 / 0.25)
    assert r.success_probability == pytest.approx(1.0)
    assert r.aborted == 0 and abs(r.mean_cost - 8.0) <= 4.5 * r.stderr
    d = r.to_dict()
    assert d["success_probability"] == pytest.approx(1.0) and d["measured"] == pytest.approx(r.mean_cost)


TRAP = """
name: trap
start: a
subtasks: {P1: spin}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: a, p: 1}]},
      manual: {cost: 3, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_a_never_finishing_plan_is_reported_as_such(capsys, tmp_path):
    task = vaplan.loads_task(TRAP, source="trap.yaml")
    r = simulate(task, PolicySpec("plan", ("P1",)), trials=20, seed=1, workers=1,
                 failure=FailureHandling(max_visits=50))
    assert math.isinf(r.predicted) and r.aborted == 20 and r.successes == 0
    d = r.to_dict()
    assert d["predicted"] is None and d["measured"] is None and d["z"] is None and d["stderr"] is None
    assert d["success_probability"] == 0.0
    f = tmp_path / "trap.yaml"
    f.write_text(TRAP)
    from vaplan.cli import main

    assert main(["simulate", str(f), "--plan", "P1", "--trials", "3", "--workers", "1", "--no-progress",
                 "--store", str(tmp_path / "t.db")]) == 0
    out = capsys.readouterr().out
    assert "never finishes" in out


# -- the simulated mean against the engine's E on random cyclic tasks ------------------------------
def reference(task, auto):
    """E and P(goal) from the start by a plain linear solve of the absorbing chain (every mode here
    has one group): E = c + sum p (c_o + E_o) + f (c_f + E_fail_to), P = sum p P_o + f P_fail_to."""
    ids = [n for n in task.nodes if not task.nodes[n].is_goal]
    ix = {n: i for i, n in enumerate(ids)}
    k = len(ids)
    A, b, Pb = np.eye(k), np.zeros(k), np.zeros(k)
    for nid in ids:
        nd = task.nodes[nid]
        md = nd.mode_for(nd.subtask in auto)
        g = md.groups[0]
        i = ix[nid]
        b[i] = md.cost + sum(o.p * o.cost for o in g.outcomes) + g.failure_probability * g.failure_cost
        for o in g.outcomes:
            if o.to in ix:
                A[i, ix[o.to]] -= o.p
            else:
                Pb[i] += o.p
        if g.failure_to is not None and g.failure_to in ix:
            A[i, ix[g.failure_to]] -= g.failure_probability
    return np.linalg.solve(A, b)[ix[task.start]], np.linalg.solve(A, Pb)[ix[task.start]]


@st.composite
def cyclic_tasks(draw):
    n = draw(st.integers(2, 5))
    lines = ["name: random loops", "start: n0", "subtasks: {" + ", ".join(f"P{i}: s{i}" for i in range(n)) + "}",
             "nodes:"]
    for i in range(n):
        modes = []
        for mode in ("autonomous", "manual"):
            p = draw(st.floats(0.55, 0.95))
            back = draw(st.sampled_from(["none", "self", "start", "earlier"]))
            loop = draw(st.floats(0.0, 0.3)) if i > 0 else 0.0
            outs = [f"{{to: {'g' if i == n - 1 else f'n{i + 1}'}, p: {p * (1 - loop):.4f}, cost: 0.5}}"]
            if loop > 0.01:
                outs.append(f"{{to: n{draw(st.integers(0, i - 1))}, p: {p * loop:.4f}}}")
            fail = ""
            if back == "self":
                fail = f", failure_to: n{i}"
            elif back == "start":
                fail = ", failure_to: n0"
            elif back == "earlier" and i > 0:
                fail = f", failure_to: n{draw(st.integers(0, i - 1))}"
            cost = draw(st.floats(0.5, 5.0))
            modes.append(f"{mode}: {{cost: {cost:.3f}, next: [{', '.join(outs)}], failure_cost: 1.5{fail}}}")
        lines.append(f"  n{i}: {{subtask: P{i}, {', '.join(modes)}}}")
    lines.append("  g: {goal: true}")
    plan = draw(st.sets(st.sampled_from([f"P{i}" for i in range(n)])))
    return "\n".join(lines), sorted(plan)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(cyclic_tasks(), st.integers(0, 10_000))
def test_simulated_mean_converges_to_the_engine_on_cyclic_tasks(case, seed):
    text, plan = case
    task = vaplan.loads_task(text, warn=False)
    E_ref, P_ref = reference(task, set(plan))
    # no caps: a plan with a finite E ends with probability 1, so every trial runs until it finishes
    r = simulate(task, PolicySpec("plan", tuple(plan)), trials=1500, seed=seed, workers=1,
                 failure=FailureHandling(max_failures=None, max_visits=None))
    assert r.predicted == pytest.approx(E_ref, rel=1e-9)
    assert r.success_probability == pytest.approx(P_ref, rel=1e-9, abs=1e-12)
    assert r.aborted == 0
    assert abs(r.mean_cost - E_ref) <= 4.5 * r.stderr, (text, plan, r.mean_cost, E_ref, r.stderr)
    se_p = math.sqrt(max(P_ref * (1 - P_ref), 1e-4) / r.trials)
    assert abs(r.measured_success - P_ref) <= 4.5 * se_p


def test_trial_results_pickle(task):
    import pickle

    _, r = run(task, P1=lambda ctx: Success("b", 2.0), P2=lambda ctx: Success("c", 3.0),
               P3=lambda ctx: Success("g", 1.0))
    assert pickle.loads(pickle.dumps(r)) == r
