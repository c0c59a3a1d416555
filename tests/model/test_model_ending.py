"""Loops that never end, decided on the graph alone: the model's qualitative checks against the
engine's numbers (E infinite exactly where the plan may never finish)."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.model import ending_nodes, trapped_plan
from vaplan.testing import tasks

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(task=tasks(max_nodes=10, group_prob=0.3, loop_prob=0.5), data=st.data())
def test_ending_nodes_are_where_the_engine_finds_a_finite_cost(task, data):
    auto = data.draw(st.lists(st.sampled_from(list(task.subtasks)), unique=True))
    finite = {nid for nid, v in vaplan.expected_cost(task, auto).nodes.items() if not math.isinf(v)}
    event("some node never ends" if finite != set(task.nodes) else "every node ends")
    assert ending_nodes(task, auto) == finite


def _engine_trapped_plan(task):
    """The first of the 2 K + 2 checked plans whose E(start) is infinite, by the engine, with the
    nodes of infinite E it can reach (the same candidates, in the same order)."""
    sw = list(task.switchable)
    candidates = [(), tuple(sw)]
    for s in sw:
        candidates += [(s,), tuple(x for x in sw if x != s)]
    for auto in dict.fromkeys(candidates):
        res = vaplan.expected_cost(task, auto)
        if res.finishes:
            continue
        reach, stack = {task.start}, [task.start]
        while stack:
            node = task.nodes[stack.pop()]
            mode = node.mode_for(node.subtask in auto)
            groups = () if mode is None else mode.groups
            for t in [o.to for g in groups for o in g.outcomes] + [
                    g.failure_to for g in groups if g.failure_to and g.failure_probability > 0]:
                if t not in reach:
                    reach.add(t)
                    stack.append(t)
        return auto, [nid for nid, v in res.nodes.items() if math.isinf(v) and nid in reach]
    return None


@SETTINGS
@given(task=tasks(max_nodes=10, group_prob=0.3, loop_prob=0.5))
def test_trapped_plan_agrees_with_the_engine(task):
    want = _engine_trapped_plan(task)
    event("trapped" if want else "not trapped")
    assert trapped_plan(task) == want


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
