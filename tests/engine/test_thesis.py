"""The thesis reading (every failure ends the task at a constant cost, Eq. 3.8, 3.11-3.15 as printed)
against a plainly written evaluator, and its derived constants against the loop solver's values."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from support.thesis import REGRASP, finish_constants, thesis_reference, with_failures
from vaplan.engine.reference import reference_expected_costs
from vaplan.engine.thesis import outcome_cycle, thesis_failure_costs, thesis_task
from vaplan.errors import PlanError
from vaplan.model import dump_task, loads_task

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _close(a: float, b: float, tol: float = 1e-8) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=tol, abs_tol=tol)


def _plan(task, data) -> list[str]:
    return data.draw(st.lists(st.sampled_from(list(task.subtasks)), unique=True))


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 10), k=st.integers(1, 4), data=st.data())
def test_thesis_reading_equals_the_plain_evaluator(seed, n, k, data):
    """Random acyclic graphs, failures ahead (with or without a cost) and back (with a cost)."""
    task = with_failures(seed, n, k, back_absent=False)
    auto = _plan(task, data)
    res = vaplan.expected_cost(task, auto, semantics="thesis")
    ref = thesis_reference(task, set(auto), finish_constants(task, auto))
    for nid in task.nodes:
        assert _close(res.nodes[nid], ref[nid]), (nid, res.nodes[nid], ref[nid])
    assert res.semantics == "thesis" and res.to_dict()["semantics"] == "thesis"
    fin = vaplan.expected_cost(task, auto)
    assert fin.semantics == "finish"
    if all(len(m.groups) == 1 for node in task.nodes.values() for m in node.modes.values()):
        # a failure with a cost ends the pass where the finish reading goes on (with several groups
        # the readings may follow different groups, so no such order holds)
        assert res.success_probability <= fin.success_probability + 1e-9


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 10), k=st.integers(1, 4), data=st.data())
def test_derived_constants_are_the_loop_solvers_values(seed, n, k, data):
    """A failure without a cost that goes somewhere (ahead, or back: a restart, a retry, a
    fall-back) costs the thesis' constant E(failure_to) of the finish reading of the same plan,
    computed once by the loop solver (checked against the plain reference solver here): put into
    the plain, loop-free Eq. 3.8, they give the thesis reading at every node. Where no failure that
    goes somewhere has a cost, that is the finish reading's E itself."""
    task = with_failures(seed, n, k, back_absent=True)
    auto = _plan(task, data)
    res = vaplan.expected_cost(task, auto, semantics="thesis")
    constants = finish_constants(task, auto)
    ref_finish = reference_expected_costs(task, auto)
    for t, v in constants.items():
        assert _close(v, ref_finish[t], 1e-7), (t, v, ref_finish[t])
    ref = thesis_reference(task, set(auto), constants)
    for nid in task.nodes:
        assert _close(res.nodes[nid], ref[nid], 1e-7), (nid, res.nodes[nid], ref[nid])
    if not any(g.failure_to is not None and g.failure_cost > 0
               for node in task.nodes.values() for m in node.modes.values() for g in m.groups):
        fin = vaplan.expected_cost(task, auto)
        for nid in task.nodes:
            assert _close(res.nodes[nid], fin.nodes[nid], 1e-7), (nid, res.nodes[nid], fin.nodes[nid])
    # and the constants the reading reports are those values
    for c in thesis_failure_costs(task, auto):
        if c.rule in ("forward", "back"):
            assert _close(c.cost, constants[c.to])
        elif c.rule == "given":
            assert c.cost == task.get(c.path) > 0


def test_restart_constant_by_hand():
    """Two steps, a failure at the second restarts at no cost: the constant is E(start) of the
    loop, x = (2 + 0.5 * 3) / (1 - 0.5 * 0.25) = 4; a measured reset of 5 s instead ends the task."""
    text = """
name: restart
start: a
subtasks: {s: step}
nodes:
  a: {fixed: {cost: 2, next: [{to: b, p: 0.5}, {to: c, p: 0.5}]}}
  b: {subtask: s, autonomous: {cost: 3, next: [{to: g, p: 0.75}], failure_to: a},
      manual: {cost: 4, next: [{to: g, p: 1}]}}
  c: {fixed: {next: [{to: g, p: 1}]}}
  g: {goal: true}
"""
    task = loads_task(text)
    x = (2 + 0.5 * 3) / (1 - 0.5 * 0.25)
    assert vaplan.expected_cost(task, ["s"]).expected_cost == pytest.approx(x)
    thesis = vaplan.expected_cost(task, ["s"], semantics="thesis")
    assert thesis.expected_cost == pytest.approx(x)  # no failure cost: the restart's cost to go, exact
    (c,) = thesis_failure_costs(task, ["s"])
    assert (c.rule, c.to, c.failure_probability) == ("back", "a", 0.25) and c.cost == pytest.approx(x)
    measured = task.with_values({"nodes.b.autonomous.failure_cost": 5.0})
    assert vaplan.expected_cost(measured, ["s"], semantics="thesis").expected_cost == pytest.approx(
        2 + 0.5 * (3 + 0.25 * 5))
    assert vaplan.expected_cost(measured, ["s"]).expected_cost == pytest.approx(
        (2 + 0.5 * (3 + 0.25 * 5)) / (1 - 0.5 * 0.25))


def test_a_failure_cost_of_zero_is_no_failure_cost():
    """``failure_cost: 0`` and no ``failure_cost`` read the same (the writer leaves a zero out, so a
    round trip keeps the reading); any positive cost is a measured constant."""
    base = """
name: z
start: a
subtasks: {s: step}
nodes:
  a: {subtask: s, autonomous: {cost: 1, next: [{to: g, p: 0.5}]FC, failure_to: a},
      manual: {cost: 9, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""
    absent = loads_task(base.replace("FC", ""))
    zero = loads_task(base.replace("FC", ", failure_cost: 0"))
    tiny = loads_task(base.replace("FC", ", failure_cost: 1e-9"))
    for t in (absent, zero, loads_task(dump_task(zero))):
        assert vaplan.expected_cost(t, ["s"], semantics="thesis").expected_cost == pytest.approx(2.0)
    assert vaplan.expected_cost(tiny, ["s"], semantics="thesis").expected_cost == pytest.approx(1.0)
    # no cost: the constant is E(a) of the finish reading (2), so E agrees; the pass that fails
    # does not reach the goal, so P(goal) is the one-pass probability
    res = vaplan.expected_cost(absent, ["s"], semantics="thesis")
    assert res.success_probability == pytest.approx(0.5)
    assert vaplan.expected_cost(absent, ["s"]).success_probability == pytest.approx(1.0)


def test_outcome_cycles_have_no_thesis_reading():
    task = loads_task(REGRASP, source="regrasp.yaml")
    assert outcome_cycle(task) == ["grasp", "check", "grasp"]
    with pytest.raises(PlanError, match=r"^regrasp\.yaml: no thesis reading: the outcomes form a cycle "
                                        r"grasp -> check -> grasp") as err:
        vaplan.expected_cost(task, semantics="thesis")
    assert "\n" not in str(err.value)
    for call in (lambda: vaplan.levels(task, semantics="thesis"), lambda: vaplan.optimum(task, semantics="thesis")):
        with pytest.raises(PlanError, match="no thesis reading"):
            call()
    assert vaplan.expected_cost(task).finishes  # the finish reading solves it


def test_failure_loops_are_not_outcome_cycles(examples_dir):
    for name in ("disinfection", "bin_picking_cluttered", "pick_and_place_vap"):
        task = vaplan.load_task(examples_dir / f"{name}.yaml")
        assert task.cyclic and outcome_cycle(task) is None
        thesis_task(task)


def test_unknown_semantics_lists_the_readings():
    task = vaplan.testing.toy_task()
    with pytest.raises(PlanError, match=r"semantics must be one of 'finish', 'thesis', got 'thsis'"):
        vaplan.expected_cost(task, semantics="thsis")


def test_both_readings_agree_without_failures_that_go_somewhere():
    task = vaplan.testing.toy_task("chain")
    assert thesis_task(task) is task
    for auto in ([], ["A"], ["A", "B"]):
        assert vaplan.expected_cost(task, auto, semantics="thesis").expected_cost == \
            vaplan.expected_cost(task, auto).expected_cost


@pytest.mark.parametrize("seed", range(12))
def test_storm_agrees_with_the_thesis_reading(seed, tmp_path):
    """The thesis reading's model (:func:`thesis_task`, exported to PRISM) checked by Storm: failures
    with a cost end in the absorbing failure state, the others keep their transition."""
    from support.storm import storm_value
    from vaplan.export import prism_property

    task = with_failures(seed, 9, 3, back_absent=True)
    thesis = thesis_task(task)
    for auto in ((), tuple(task.subtasks)):
        ours = vaplan.expected_cost(task, auto, semantics="thesis").expected_cost
        theirs = storm_value(thesis, auto, prism_property(thesis, auto), tmp_path)
        assert _close(ours, theirs, 1e-6), (auto, ours, theirs)
