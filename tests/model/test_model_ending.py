"""Loops that never end, decided on the graph alone: the model's qualitative checks against the
engine's numbers (E infinite exactly where the plan may never finish)."""

from __future__ import annotations

import math
from itertools import product

from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.model import ENUMERATE_MAX, ending_nodes, trapped_plan
from vaplan.testing import tasks

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(task=tasks(max_nodes=10, group_prob=0.3, loop_prob=0.5), data=st.data())
def test_ending_nodes_are_where_the_engine_finds_a_finite_cost(task, data):
    auto = data.draw(st.lists(st.sampled_from(list(task.subtasks)), unique=True))
    finite = {nid for nid, v in vaplan.expected_cost(task, auto).nodes.items() if not math.isinf(v)}
    event("some node never ends" if finite != set(task.nodes) else "every node ends")
    assert ending_nodes(task, auto) == finite


def _successors(task, nid, auto):
    node = task.nodes[nid]
    mode = node.mode_for(node.subtask in auto)
    groups = () if mode is None else mode.groups
    return [o.to for g in groups for o in g.outcomes] + [
        g.failure_to for g in groups if g.failure_to and g.failure_probability > 0]


@SETTINGS
@given(task=tasks(max_nodes=10, group_prob=0.3, loop_prob=0.5))
def test_trapped_plan_agrees_with_the_engine(task):
    """None exactly when every plan finishes (by the engine, every plan enumerated); otherwise a
    plan the engine says may never finish and a closed loop of infinite E under it (the nodes that
    lead into the loop are not listed)."""
    sw = list(task.switchable)
    assume(len(sw) <= ENUMERATE_MAX)
    plans = [tuple(s for s, on in zip(sw, bits, strict=True) if on) for bits in product((False, True), repeat=len(sw))]
    never = [auto for auto in plans if not vaplan.expected_cost(task, auto).finishes]
    got = trapped_plan(task)
    event("trapped" if never else "not trapped")
    if not never:
        assert got is None
        return
    assert got is not None
    auto, loop = got
    res = vaplan.expected_cost(task, auto)
    assert not res.finishes and loop and all(math.isinf(res.nodes[n]) for n in loop)
    assert all(t in loop for n in loop for t in _successors(task, n, auto))


def test_a_retry_loop_without_an_exit_traps_only_the_plan_that_enters_it():
    task = vaplan.loads_task("""
name: trap
start: a
subtasks: {P1: pick}
nodes:
  a:
    subtask: P1
    autonomous: {cost: 1, next: [{to: b, p: 1}]}
    manual: {cost: 5, next: [{to: g, p: 1}]}
  b: {fixed: {cost: 1, next: [{to: b, p: 0.5}, {to: a, p: 0.5}]}}
  g: {goal: true}
""", warn=False)
    assert ending_nodes(task) == {"a", "b", "g"}
    assert ending_nodes(task, ["P1"]) == {"g"}
    assert trapped_plan(task) == (("P1",), ["a", "b"])
