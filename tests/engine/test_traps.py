"""Loops that trap plans: each reported class is exact (every plan of it never leaves the loop once
there), the classes cover every trapped plan, and a loop lists only its own nodes. Checked against
every plan of random task graphs with loops, priced by the engine."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import HealthCheck, assume, given, settings

import vaplan
from vaplan.engine import never_ending_loops, refuse_never_ending_loops, trapping_loops
from vaplan.errors import TaskFormatError
from vaplan.testing import tasks


def all_plans(task):
    sw = task.switchable
    for bits in itertools.product((False, True), repeat=len(sw)):
        yield frozenset(s for s, on in zip(sw, bits, strict=True) if on)


def matches(plan, modes):
    return all((s in plan) == (m == "autonomous") for s, m in modes)


def moves(task, plan, nid):
    """(targets, can end here) of node ``nid`` under ``plan``: every group of its mode."""
    node = task.nodes[nid]
    if node.is_goal:
        return [], True
    mode = node.mode_for(node.subtask in plan)
    targets, ends = [], False
    for g in mode.groups:
        targets += [o.to for o in g.outcomes]
        if g.failure_probability > 0:
            if g.failure_to is None:
                ends = True
            else:
                targets.append(g.failure_to)
    return targets, ends


def closed_without_end(task, plan, nodes):
    """Plain reference: from ``nodes`` under ``plan`` no goal or abort can be reached."""
    seen, stack = set(nodes), list(nodes)
    while stack:
        targets, ends = moves(task, plan, stack.pop())
        if ends:
            return False
        for t in targets:
            if t not in seen:
                seen.add(t)
                stack.append(t)
    return True


def strongly_connected(task, plan, nodes):
    inside = set(nodes)
    for a in nodes:
        seen, stack = {a}, [a]
        while stack:
            for t in moves(task, plan, stack.pop())[0]:
                if t in inside and t not in seen:
                    seen.add(t)
                    stack.append(t)
        if seen != inside:
            return False
    return True


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(tasks(max_nodes=8, max_subtasks=4, loop_prob=0.5))
def test_trap_classes_are_exact_and_complete(task):
    assume(task.cyclic and not never_ending_loops(task))
    traps = trapping_loops(task)
    for trap in traps:
        example = frozenset(trap.example)
        assert matches(example, trap.modes)
        assert not vaplan.expected_cost(task, sorted(example)).finishes
        assert strongly_connected(task, example, trap.loop)  # only the loop's own nodes
        for plan in all_plans(task):
            if matches(plan, trap.modes):
                assert closed_without_end(task, plan, trap.loop), (trap, sorted(plan))
    for plan in all_plans(task):
        if not vaplan.expected_cost(task, sorted(plan)).finishes:
            assert any(matches(plan, t.modes) for t in traps), sorted(plan)


TWO = """
name: two loops
start: S
subtasks: {P1: pick, P2: place, P3: check}
nodes:
  S: {fixed: {next: [{to: a, p: 1}]}}
  a: {subtask: P1, autonomous: {next: [{to: b, p: 1}]}, manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {next: [{to: a, p: 1}]}, manual: {cost: 2, next: [{to: c, p: 0.9}], failure_to: b}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.5}], failure_to: c},
      manual: {cost: 3, next: [{to: d, p: 1}]}}
  d: {subtask: P1, autonomous: {next: [{to: c, p: 1}]}, manual: {cost: 1, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_every_trapped_class_is_named_with_its_loop_only():
    task = vaplan.loads_task(TWO)
    got = [(t.modes, t.loop) for t in trapping_loops(task)]
    # P2 autonomous traps in a <-> b whatever P1 and P3 do; P3 manual with P1 autonomous in c <-> d
    assert got == [((("P2", "autonomous"),), ("a", "b")),
                   ((("P1", "autonomous"), ("P3", "manual")), ("c", "d"))]
    assert all("S" not in loop for _, loop in got)
    lines = [t.describe() for t in trapping_loops(task)]
    assert lines[0].startswith("plans running P2 autonomously never leave the loop a, b once there")
    assert lines[1].startswith("plans running P1 autonomously and P3 manually never leave the loop c, d")


def test_a_loop_no_plan_leaves_is_refused_by_name():
    stuck = TWO.replace("manual: {cost: 1, next: [{to: g, p: 1}]}", "manual: {cost: 1, next: [{to: c, p: 1}]}")
    stuck = stuck.replace("next: [{to: g, p: 0.5}], failure_to: c}", "next: [{to: d, p: 0.5}, {to: g, p: 0.5}]}")
    refuse_never_ending_loops(vaplan.loads_task(stuck))  # c's autonomous mode reaches g: no error
    stuck = stuck.replace("{to: d, p: 0.5}, {to: g, p: 0.5}", "{to: d, p: 1}").replace("  g: {goal: true}\n", "  g: {goal: true}\n  h: {fixed: {next: [{to: g, p: 1}]}}\n")
    with pytest.warns(vaplan.errors.VaplanWarning, match="unreachable"):
        task = vaplan.loads_task(stuck, source="t.yaml")
    with pytest.raises(TaskFormatError, match=r"^t.yaml: nodes.c: a loop that no plan ever leaves .*: c, d$"):
        refuse_never_ending_loops(task, source="t.yaml")


ROUNDING = """
name: rounding
start: n0
subtasks: {s0: pick}
nodes:
  n0: {subtask: s0, autonomous: {cost: 18.5, next: [{to: n1, p: 0.621882}], failure_cost: 21.4, failure_to: n0},
       manual: {cost: 1.0, next: [{to: n0, p: 0.927376}, {to: n0, p: 0.058178}, {to: n0, p: 0.014446}],
                failure_cost: 32.8}}
  n1: {goal: true}
"""


def test_probabilities_summing_to_one_in_decimal_are_not_a_failure():
    # 0.927376 + 0.058178 + 0.014446 is 1 - 1.1e-16 in binary: that rounding is no way out of the loop
    task = vaplan.loads_task(ROUNDING)
    assert task.nodes["n0"].modes["manual"].groups[0].failure_probability == 0.0
    assert [(t.modes, t.loop) for t in trapping_loops(task)] == [((("s0", "manual"),), ("n0",))]
    assert not vaplan.expected_cost(task, []).finishes
    auto = vaplan.expected_cost(task, ["s0"])
    assert auto.finishes and auto.expected_cost == pytest.approx(18.5 / 0.621882 + 21.4 * (1 - 0.621882) / 0.621882)


def test_a_rounding_self_loop_group_is_passed_over_for_the_group_that_leaves():
    grouped = ROUNDING.replace(
        "manual: {cost: 1.0, next: [{to: n0, p: 0.927376}, {to: n0, p: 0.058178}, {to: n0, p: 0.014446}],\n"
        "                failure_cost: 32.8}",
        "manual: {cost: 1.0, groups: [{next: [{to: n0, p: 0.927376}, {to: n0, p: 0.058178}, {to: n0, p: 0.014446}],"
        " failure_cost: 32.8}, {next: [{to: n1, p: 0.5}], failure_cost: 2}]}")
    task = vaplan.loads_task(grouped)
    assert trapping_loops(task) == []
    got = vaplan.expected_cost(task, [])
    assert got.finishes and got.expected_cost == pytest.approx(1.0 + 0.5 * 2)
