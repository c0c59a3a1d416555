"""Loops that trap plans on tasks with modes of their own: every reported class is exact (every
modes plan of it never leaves the loop once there), the classes cover every modes plan that may never
finish (the ladder's and the optimum's plans among them), and a loop lists only its own nodes.
Checked against every modes plan of random task graphs with loops, priced by the engine."""

from __future__ import annotations

import itertools

from hypothesis import HealthCheck, assume, given, settings

import vaplan
from vaplan.engine import never_ending_loops, trapping_loops
from vaplan.model import choices, resolve
from vaplan.planners.modes import mode_ladder
from vaplan.testing import modes_tasks


def all_plans(task):
    ch = choices(task)
    for combo in itertools.product(*ch.values()):
        yield dict(zip(ch, combo, strict=True))


def matches(plan, modes) -> bool:
    allowed: dict[str, set[str]] = {}
    for s, m in modes:
        allowed.setdefault(s, set()).add(m)
    return all(plan[s] in ms for s, ms in allowed.items())


def moves(task, plan, nid):
    """(targets, can end here) of node ``nid`` under the modes plan: every group of the mode it runs."""
    node = task.nodes[nid]
    if node.is_goal:
        return [], True
    low = min(task.modes, key=lambda m: task.modes[m])
    mode = node.modes[resolve(task, node, plan.get(node.subtask, low))]
    targets, ends = [], False
    for g in mode.groups:
        targets += [o.to for o in g.outcomes]
        if g.failure_probability > 0:
            if g.failure_to is None:
                ends = True
            else:
                targets.append(g.failure_to)
    return targets, ends


def closed_without_end(task, plan, nodes) -> bool:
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


def strongly_connected(task, plan, nodes) -> bool:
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


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(modes_tasks(max_nodes=8, max_subtasks=3, loop_prob=0.5))
def test_modes_trap_classes_are_exact_and_complete(task):
    assume(task.cyclic and not never_ending_loops(task))
    traps = trapping_loops(task)
    for trap in traps:
        example = dict(trap.plan)
        assert matches(example, trap.modes)
        assert not vaplan.expected_cost(task, modes=example).finishes
        assert strongly_connected(task, example, trap.loop)  # only the loop's own nodes
        for plan in all_plans(task):
            if matches(plan, trap.modes):
                assert closed_without_end(task, plan, trap.loop), (trap, plan)
    for plan in all_plans(task):
        if not vaplan.expected_cost(task, modes=plan).finishes:
            assert any(matches(plan, t.modes) for t in traps), plan
    for lv in mode_ladder(task):  # what the ladder produces: a never-finishing level is warned of
        if lv.expected_cost == float("inf"):
            assert any(matches(lv.modes, t.modes) for t in traps), lv.modes


GRADED_TRAP = """
name: graded trap
modes: {manual: 0, assisted: 0.5, autonomous: 1}
start: a
subtasks: {P1: pick, P2: place}
nodes:
  a: {subtask: P1, manual: {cost: 5, next: [{to: b, p: 1}]}, autonomous: {cost: 1, next: [{to: b, p: 1}]}}
  b: {subtask: P2, manual: {cost: 2, next: [{to: g, p: 1}]}, assisted: {cost: 1, next: [{to: a, p: 1}]},
      autonomous: {cost: 0.5, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_a_loop_only_the_middle_mode_closes_is_warned_of():
    """Neither the lowest nor the highest plan is trapped: only P2 assisted closes the loop."""
    task = vaplan.loads_task(GRADED_TRAP)
    traps = trapping_loops(task)
    assert [(t.loop, t.modes) for t in traps] == [(("a", "b"), (("P2", "assisted"),))]
    assert traps[0].describe() == ("plans running P2 assisted never leave the loop a, b once there "
                                   "(e.g. --plan P1=manual,P2=assisted may never finish)")


def test_vaplan_check_warns_of_the_middle_mode_loop(capsys, tmp_path):
    import json

    from vaplan.cli import main

    f = tmp_path / "graded_trap.yaml"
    f.write_text(GRADED_TRAP)
    assert main(["check", str(f), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [w for w in d["warnings"] if w.startswith("loops:")] == [
        "loops: plans running P2 assisted never leave the loop a, b once there "
        "(e.g. --plan P1=manual,P2=assisted may never finish)"]
