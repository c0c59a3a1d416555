"""Task graphs with loops: the compiled loop solver against the plain reference, hand-computed cases
and Storm."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import vaplan
from support.storm import storm_value
from vaplan.engine import _loops, compile_task
from vaplan.engine.reference import reference_values
from vaplan.testing import random_task_dict, tasks

SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _close(a: float, b: float, tol: float = 1e-9) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=tol, abs_tol=tol)


def _plan(task, data):
    return data.draw(st.lists(st.sampled_from(list(task.subtasks)), unique=True))


@SETTINGS
@given(task=tasks(max_nodes=10, group_prob=0.3, loop_prob=0.4), data=st.data())
def test_loops_equal_reference(task, data):
    auto = _plan(task, data)
    res = vaplan.expected_cost(task, auto)
    E, P = reference_values(task, auto)
    for nid in task.nodes:
        assert _close(res.nodes[nid], E[nid], 1e-8), (nid, res.nodes[nid], E[nid])
        assert _close(res.node_success[nid], P[nid], 1e-8), (nid, res.node_success[nid], P[nid])
    assert _close(res.success_probability, P[task.start], 1e-8)
    d = res.to_dict()
    json.dumps(d, allow_nan=False)  # never NaN or Infinity in the JSON
    assert d["expected_cost"] == (None if math.isinf(E[task.start]) else res.expected_cost)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(task=tasks(max_nodes=12, group_prob=0.3, loop_prob=0.5), data=st.data())
def test_affine_and_sparse_paths_agree_with_dense(task, data):
    """Cutting re-entry nodes (components above 1 or 2 nodes) and the sparse fallback (no cuts
    allowed) give the dense solve's values."""
    ct = compile_task(task)
    assume(ct.cyclic)  # an acyclic task has no loop solve to cut
    plan = ct.plan_vector(_plan(task, data))
    E0, P0 = _loops.evaluate(ct, plan)
    for dense_max, f_max in ((1, 8), (2, 3), (1, 0)):
        E, P = _loops.evaluate(ct, plan, dense_max=dense_max, f_max=f_max)
        for a, b in zip(E, E0, strict=True):
            assert _close(a, b, 1e-8)
        for a, b in zip(P, P0, strict=True):
            assert _close(a, b, 1e-8)


def _restart(p: float, c: float, fc: float = 0.0) -> vaplan.Task:
    return vaplan.loads_task(f"""
name: restart
start: a
subtasks: {{P1: pick}}
nodes:
  a: {{subtask: P1, manual: {{cost: {c}, next: [{{to: g, p: {p}}}], failure_cost: {fc}, failure_to: a}}}}
  g: {{goal: true}}
""")


@pytest.mark.parametrize("p", [1.0, 0.5, 0.1, 1e-6])
def test_geometric_restart_costs_c_over_p(p):
    res = vaplan.expected_cost(_restart(p, 3.0))
    assert res.expected_cost == pytest.approx(3.0 / p, rel=1e-9)
    assert res.success_probability == pytest.approx(1.0)
    # with a recovery cost per failure: (c + (1 - p) fc) / p
    res = vaplan.expected_cost(_restart(p, 3.0, 2.0))
    assert res.expected_cost == pytest.approx((3.0 + (1 - p) * 2.0) / p, rel=1e-9)


def test_restart_through_several_steps_is_hand_computed():
    t = vaplan.loads_task("""
name: two steps
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.5}], failure_cost: 1, failure_to: a},
      manual: {cost: 6, next: [{to: b, p: 1}]}}
  b: {fixed: {cost: 1, next: [{to: g, p: 0.8}], failure_to: a, failure_cost: 3}}
  g: {goal: true}
""")
    # E_a = 2 + .5 E_b + .5 (1 + E_a), E_b = 1 + .2 (3 + E_a)  ->  E_a = 8.25
    assert vaplan.expected_cost(t, ["P1"]).expected_cost == pytest.approx(8.25)
    # manual: E_a = 6 + E_b, E_b = 1.6 + .2 E_a -> E_a = 9.5
    assert vaplan.expected_cost(t).expected_cost == pytest.approx(9.5)


NEVER = """
name: trap
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, autonomous: {cost: 0, next: [{to: b, p: 1}]}, manual: {cost: 5, next: [{to: g, p: 1}]}}
  b: {fixed: {cost: 0, next: [{to: a, p: 1}]}}
  g: {goal: true}
"""


def test_a_zero_cost_loop_never_finishes():
    t = vaplan.loads_task(NEVER)
    res = vaplan.expected_cost(t, ["P1"])
    assert res.expected_cost == math.inf and not res.finishes
    assert res.success_probability == 0.0
    assert res.to_dict()["expected_cost"] is None and res.to_dict()["nodes"]["b"] is None
    assert vaplan.expected_cost(t).expected_cost == 5.0


def test_a_loop_leaking_to_an_abort_finishes():
    t = vaplan.loads_task("""
name: leak
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, manual: {cost: 1, next: [{to: a, p: 0.5}, {to: g, p: 0.25}], failure_cost: 4}}
  g: {goal: true}
""")
    res = vaplan.expected_cost(t)
    # E = 1 + .5 E + .25 * 4  ->  E = 4;  P = .5 P + .25  ->  P = .5
    assert res.expected_cost == pytest.approx(4.0)
    assert res.success_probability == pytest.approx(0.5)


def test_groups_avoid_a_loop_that_never_ends():
    t = vaplan.loads_task("""
name: groups
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, manual: {cost: 1, groups: [{next: [{to: a, p: 1}]}, {next: [{to: g, p: 0.5}], failure_cost: 2}]}}
  g: {goal: true}
""")
    res = vaplan.expected_cost(t)
    assert res.expected_cost == pytest.approx(2.0)  # the looping group is free but never ends
    assert res.success_probability == pytest.approx(0.5)


def test_acyclic_failure_to_goes_forward():
    t = vaplan.loads_task("""
name: fallback
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, manual: {cost: 1, next: [{to: g, p: 0.5}], failure_cost: 2, failure_to: b}}
  b: {fixed: {cost: 10, next: [{to: g, p: 1}]}}
  g: {goal: true}
""")
    assert not t.cyclic
    res = vaplan.expected_cost(t)
    assert res.expected_cost == pytest.approx(1 + 0.5 * (2 + 10))
    assert res.success_probability == pytest.approx(1.0)


# -- Storm -------------------------------------------------------------------------------------------
def _storm_check(task, auto, prop: str, tmp_path) -> float:
    return storm_value(task, auto, prop, tmp_path)


@pytest.mark.parametrize("seed", range(16))
def test_storm_agrees_on_random_cyclic_chains(seed, tmp_path):
    gp = 0.0 if seed % 2 == 0 else 0.5  # DTMCs, or MDPs (minimum expected reward)
    task = vaplan.parse_task(random_task_dict(seed, n_nodes=9, n_subtasks=3, group_prob=gp, loop_prob=0.4),
                             warn=False)
    from vaplan.export import prism_property

    for auto in ((), tuple(task.subtasks)):
        res = vaplan.expected_cost(task, auto)
        theirs = _storm_check(task, auto, prism_property(task, auto), tmp_path)
        assert _close(res.expected_cost, theirs, 1e-6), (auto, res.expected_cost, theirs)
        if gp == 0.0:
            p = _storm_check(task, auto, 'P=? [ F "goal" ]', tmp_path)
            assert _close(res.success_probability, p, 1e-6), (auto, res.success_probability, p)


def test_the_dense_limits_are_sane():
    assert _loops.DENSE_MAX >= 2 and _loops.F_MAX >= 1
    assert np.isfinite(vaplan.expected_cost(_restart(0.3, 1.0)).expected_cost)


def test_a_numerically_singular_restart_is_an_error_not_a_number():
    # a chance of 1e-300 per attempt: E is finite but far beyond double precision
    t = _restart(1e-300, 1.0)
    with pytest.raises(vaplan.PlanError, match="numerically singular"):
        vaplan.expected_cost(t)
