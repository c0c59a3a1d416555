"""Sensitivity and uncertainty on task graphs with loops, against a plain brute force.

The reference enumerates every plan and every group choice, solves each chain densely, drops the
choices that may loop forever (E = +inf) and takes the minimum: no policy iteration, no winning
region, no parametric walk.
"""

from __future__ import annotations

import itertools
import math
import pathlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.analysis import handover_threshold, sensitivity, uncertainty
from vaplan.engine import ties
from vaplan.model import parse_task

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


# -- the reference ----------------------------------------------------------------------------------

def _ref_plan(task, auto: frozenset) -> tuple[float, float]:
    """(E(start), P(goal)) of a plan by enumerating group choices (brute force)."""
    trans = [nid for nid, nd in task.nodes.items() if nd.kind != "goal"]
    if task.nodes[task.start].kind == "goal":
        return 0.0, 1.0
    idx = {nid: i for i, nid in enumerate(trans)}
    options = []
    for nid in trans:
        nd = task.nodes[nid]
        mode = nd.mode_for(nd.subtask in auto)
        options.append([(mode, g) for g in mode.groups])
    best = (math.inf, 0.0)
    for choice in itertools.product(*options):
        n = len(trans)
        P = np.zeros((n, n))
        c = np.zeros(n)
        goal = np.zeros(n)
        ends = np.zeros(n)
        for i, (mode, g) in enumerate(choice):
            f = max(0.0, 1.0 - sum(o.p for o in g.outcomes))
            c[i] = mode.cost + sum(o.p * o.cost for o in g.outcomes) + f * g.failure_cost
            for to, p in [(o.to, o.p) for o in g.outcomes] + [(g.failure_to, f)]:
                if to is None:
                    ends[i] += p
                elif task.nodes[to].kind == "goal":
                    goal[i] += p
                    ends[i] += p
                else:
                    P[i, idx[to]] += p
        # proper from the start: every node reachable from it can reach an end
        reach = {idx[task.start]}
        stack = [idx[task.start]]
        while stack:
            u = stack.pop()
            for w in np.flatnonzero(P[u] > 0):
                if w not in reach:
                    reach.add(int(w))
                    stack.append(int(w))
        can_end = set(np.flatnonzero(ends > 0).tolist())
        grew = True
        while grew:
            grew = False
            for u in range(n):
                if u not in can_end and any(P[u, w] > 0 and w in can_end for w in range(n)):
                    can_end.add(u)
                    grew = True
        if not reach <= can_end:
            continue
        r = sorted(reach)
        A = np.eye(len(r)) - P[np.ix_(r, r)]
        sol = np.linalg.solve(A, np.column_stack([c[r], goal[r]]))
        e = float(sol[r.index(idx[task.start]), 0])
        s = float(sol[r.index(idx[task.start]), 1])
        if e < best[0] and (math.isinf(best[0]) or not ties(e, best[0])):
            best = (e, s)
    return best


def _ref_optimum(task) -> float:
    sw = list(task.switchable)
    return min(_ref_plan(task, frozenset(q for q, on in zip(sw, bits, strict=True) if on))[0]
               for bits in itertools.product((0, 1), repeat=len(sw)))


def _optimal(task, plan) -> bool:
    e = _ref_plan(task, frozenset(plan))[0]
    o = _ref_optimum(task)
    return math.isfinite(e) and (e <= o or ties(e, o))


# -- random tasks with loops ------------------------------------------------------------------------

@st.composite
def loop_tasks(draw):
    n = draw(st.integers(2, 5))
    k = draw(st.integers(1, 3))
    nodes = {}
    ids = [f"n{i}" for i in range(n)]
    targets = ids + ["G"]
    probs = st.sampled_from([0.1, 0.25, 0.4, 0.5, 0.6, 0.75, 0.9])
    costs = st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.5, 6.0])

    def group(i):
        m = draw(st.integers(1, 2))
        outs, left = [], 1.0
        for j in range(m):
            # mostly forward, sometimes back (a loop)
            fwd = [t for t in targets if t == "G" or int(t[1:]) > i]
            to = draw(st.sampled_from(fwd if draw(st.booleans()) or j else targets))
            p = min(draw(probs), left)
            if p <= 0:
                break
            left -= p
            outs.append({"to": to, "p": round(p, 6), "cost": draw(costs)})
        g = {"next": outs, "failure_cost": draw(costs)}
        kind = draw(st.sampled_from(["restart", "back", "abort"]))
        if kind == "restart":
            g["failure_to"] = "n0"
        elif kind == "back":
            g["failure_to"] = draw(st.sampled_from(ids[: i + 1]))
        return g

    def mode(i):
        if draw(st.integers(0, 3)) == 0:
            return {"cost": draw(costs), "groups": [group(i), group(i)]}
        g = group(i)
        return {"cost": draw(costs), **g}

    for i, nid in enumerate(ids):
        if i == 0 and draw(st.booleans()):
            nodes[nid] = {"fixed": {"next": [{"to": "n1" if n > 1 else "G", "p": 1.0}]}}
            continue
        nodes[nid] = {"subtask": f"P{draw(st.integers(1, k))}", "autonomous": mode(i), "manual": mode(i)}
    nodes["G"] = {"goal": True}
    subtasks = {f"P{j}": f"subtask {j}" for j in range(1, k + 1)}
    used = {nd.get("subtask") for nd in nodes.values()}
    subtasks = {s: d for s, d in subtasks.items() if s in used} or {"P1": "unused"}
    doc = {"format": "vaplan/1", "name": "random loops", "start": "n0", "subtasks": subtasks, "nodes": nodes}
    return parse_task(doc, source="random.yaml", warn=False)


def _check(task, res):
    for p in res.parameters:
        assert p.low <= p.value <= p.high, p
        hi = p.high if math.isfinite(p.high) else p.value * 3 + 10
        for x in np.linspace(p.low, hi, 5)[1:-1]:
            assert _optimal(task.with_values({p.path: float(x)}), res.plan), (p, x)
        span = max(p.high - p.low if math.isfinite(p.high) else 1.0, 1e-3)
        if p.flips_high and not p.stops_finishing_high:
            xs = [p.high + f * span for f in (1e-5, 1e-4, 1e-3)]
            xs = [x for x in xs if not (p.path.endswith(".p") and x > 1.0)]
            if xs:
                assert any(not _optimal(task.with_values({p.path: x}), res.plan) for x in xs), p
        if p.flips_low and not p.stops_finishing_low:
            xs = [p.low - f * span for f in (1e-5, 1e-4, 1e-3)]
            xs = [x for x in xs if x > 0]
            if xs:
                assert any(not _optimal(task.with_values({p.path: x}), res.plan) for x in xs), p


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(loop_tasks(), st.data())
def test_sensitivity_on_loops_matches_brute_force(task, data):
    e_opt = _ref_optimum(task)
    res = sensitivity(task, paths=data.draw(st.lists(st.sampled_from([p for p, _ in task.parameters()]),
                                                     min_size=1, max_size=3, unique=True)))
    if not math.isfinite(e_opt):
        assert math.isinf(res.expected_cost) and res.parameters == ()
        assert res.to_dict()["expected_cost"] is None
        return
    assert _optimal(task, res.plan)
    assert res.expected_cost == pytest.approx(e_opt, rel=1e-7)
    _check(task, res)


RESTART = """
format: vaplan/1
name: geometric restart
start: a
subtasks: {P1: pick}
nodes:
  a:
    subtask: P1
    autonomous: {cost: 2, next: [{to: g, p: 0.5}], failure_to: a}
    manual: {cost: 6, next: [{to: g, p: 1}]}
  g: {goal: true}
"""


def test_geometric_restart_is_c_over_p_and_flips_at_one_third():
    task = vaplan.loads_task(RESTART)
    res = sensitivity(task)
    assert res.plan == ("P1",) and res.expected_cost == pytest.approx(4.0)  # E = c / p
    p = res["nodes.a.autonomous.next[0].p"]
    assert p.low == pytest.approx(1 / 3, rel=1e-9) and p.flips_low  # 2 / p = 6
    assert p.high == 1.0 and not p.flips_high
    c = res["nodes.a.autonomous.cost"]
    assert c.high == pytest.approx(3.0, rel=1e-9) and c.flips_high  # c / 0.5 = 6
    th = handover_threshold(task.with_values({"nodes.a.autonomous.next[0].p": 0.2}),
                            "nodes.a.autonomous.next[0].p")
    assert th.threshold == pytest.approx(1 / 3, rel=1e-9) and th.plan == ("P1",)


def test_plan_that_stops_finishing_is_reported():
    # the manual plan loops forever; the autonomous one stops finishing as its p -> 0
    text = RESTART.replace("manual: {cost: 6, next: [{to: g, p: 1}]}", "manual: {cost: 6, next: [{to: a, p: 1}]}")
    res = sensitivity(vaplan.loads_task(text, warn=False))
    assert res.plan == ("P1",) and res.to_dict()["success_probability"] == pytest.approx(1.0)
    p = res["nodes.a.autonomous.next[0].p"]
    assert p.low == 0.0 and p.stops_finishing_low and not p.flips_low
    assert p.to_dict()["stops_finishing_low"] is True and p.high == 1.0


NEVER = """
format: vaplan/1
name: never finishes
start: a
subtasks: {P1: pick}
nodes:
  a:
    subtask: P1
    autonomous: {cost: 2, next: [{to: a, p: 0.5}], failure_to: a}
    manual: {cost: 6, next: [{to: a, p: 1}]}
  g: {goal: true}
"""


def test_never_finishing_task_is_reported_by_sensitivity_and_uncertainty():
    task = vaplan.loads_task(NEVER, warn=False)
    res = sensitivity(task)
    assert math.isinf(res.expected_cost) and res.parameters == ()
    assert res.to_dict()["expected_cost"] is None
    unc = uncertainty(task, samples=20).to_dict()
    assert all(lv["median"] is None and lv["p_finishes"] == 0.0 for lv in unc["levels"])
    assert sum(lv["p_optimal"] for lv in unc["levels"]) == 0.0


def test_tiny_autonomous_p_is_never_optimal_once_failure_restarts():
    task = vaplan.load_task(EXAMPLES / "bin_picking_cluttered.yaml")
    paths = [p for p, _ in task.parameters() if p.startswith("nodes.select.autonomous.next[0].p")]
    tiny = task.with_values({paths[0]: 0.000001})
    assert "P3" not in sensitivity(tiny, paths=paths).plan
    best = vaplan.optimum(tiny)
    assert "P3" not in best.autonomous
    assert best.expected_cost < 100
    # and the plan that fails fast costs what a restart loop costs: about 3 s per attempt x 1e6
    fast = vaplan.expected_cost(tiny, autonomous=["P1", "P3", "P4", "P5"]).expected_cost
    assert fast > 1e6


def test_uncertainty_on_loops_agrees_with_the_engine_and_reports_success():
    task = vaplan.loads_task(RESTART)
    res = uncertainty(task, samples=50, seed=1)
    d = res.to_dict()
    lv = vaplan.levels(task)
    # no posteriors: every sample is the point estimate
    for row, level in zip(d["levels"], lv.levels, strict=True):
        assert row["median"] == pytest.approx(level.expected_cost)
        assert row["success_probability"]["median"] == pytest.approx(1.0)
        assert row["p_finishes"] == 1.0


ABORT_OFF_ONE = """
format: vaplan/1
name: a p moving off 1 lets the other plan end the trial
start: n0
subtasks: {P1: one}
nodes:
  n0: {fixed: {cost: 0, next: [{to: n1, p: 1}]}}
  n1:
    subtask: P1
    autonomous: {cost: 0.5, next: [{to: G, p: 0.1}], failure_to: n0}
    manual: {cost: 0, next: [{to: n0, p: 0.1}], failure_to: n0}
  n2:
    subtask: P1
    autonomous: {cost: 0, next: [{to: n0, p: 0.1}], failure_to: n0}
    manual: {cost: 0, next: [{to: n0, p: 0.1}], failure_to: n0}
  G: {goal: true}
"""


def test_a_plan_that_starts_to_end_the_trial_past_the_value_flips_there():
    """At p = 1 the manual plan loops for ever; below 1 n0 aborts with 1 - p, the manual plan then
    ends (for free) and beats the robot's 5 s: the interval is [1, 1], flipped below (found by the
    brute-force property above, on a task where P1 labels two nodes)."""
    task = vaplan.loads_task(ABORT_OFF_ONE, warn=False)  # n2 is unreachable, as in the example found
    res = sensitivity(task, paths=["nodes.n0.fixed.next[0].p"])
    (p,) = res.parameters
    assert res.plan == ("P1",) and res.expected_cost == pytest.approx(5.0)
    assert (p.low, p.high, p.flips_low) == (1.0, 1.0, True)
    assert not _optimal(task.with_values({p.path: 0.999}), res.plan)
