"""The compiled engine against the plain recursive reference, and against Storm."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from support import require_module
from vaplan.engine.reference import reference_expected_costs
from vaplan.testing import random_task_dict, tasks

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


@SETTINGS
@given(task=tasks(), data=st.data())
def test_engine_equals_reference_on_random_dags(task, data):
    auto = data.draw(st.lists(st.sampled_from(list(task.subtasks)), unique=True))
    res = vaplan.expected_cost(task, auto)
    ref = reference_expected_costs(task, auto)
    assert set(res.nodes) == set(task.nodes)
    for nid, v in ref.items():
        assert _close(res.nodes[nid], v), (nid, res.nodes[nid], v)
    assert _close(res.expected_cost, ref[task.start])
    assert res.to_dict()["expected_cost"] == res.expected_cost


def test_goal_is_zero_and_failure_mass_costs():
    t = vaplan.loads_task("""
name: f
start: a
subtasks: {A: a}
nodes:
  a: {subtask: A, manual: {cost: 1, next: [{to: g, p: 0.25, cost: 4}, {to: g, p: 0.25}], failure_cost: 8}}
  g: {goal: true}
""")
    # 1 + 0.25*4 + 0.5*8 = 6
    assert vaplan.expected_cost(t).expected_cost == pytest.approx(6.0)
    assert vaplan.expected_cost(t).nodes["g"] == 0.0


def test_groups_take_the_cheapest():
    t = vaplan.loads_task("""
name: g
start: a
subtasks: {A: a}
nodes:
  a: {subtask: A, manual: {cost: 1, groups: [{next: [{to: g, p: 0.5}], failure_cost: 10}, {next: [{to: g, p: 1}], failure_cost: 0}]}}
  g: {goal: true}
""")
    assert vaplan.expected_cost(t).expected_cost == pytest.approx(1.0)


def test_empty_next_fails_all_mass():
    t = vaplan.loads_task("""
name: e
start: a
subtasks: {A: a}
nodes:
  a: {subtask: A, manual: {cost: 1, next: [], failure_cost: 7}}
  g: {goal: true}
""", warn=False)
    assert vaplan.expected_cost(t).expected_cost == pytest.approx(8.0)


def test_unknown_and_non_switchable_subtasks():
    t = vaplan.loads_task("""
name: u
start: a
subtasks: {A: a, B: b}
nodes:
  a: {subtask: A, manual: {cost: 1, next: [{to: b, p: 1}]}}
  b: {subtask: B, autonomous: {cost: 1, next: [{to: g, p: 1}]}, manual: {cost: 5, next: [{to: g, p: 1}]}}
  g: {goal: true}
""")
    assert vaplan.expected_cost(t, ["A"]).expected_cost == vaplan.expected_cost(t).expected_cost == 6.0
    with pytest.raises(vaplan.PlanError, match="unknown subtask 'Z'"):
        vaplan.expected_cost(t, ["Z"])


# -- Storm cross-check ------------------------------------------------------------------------
def _storm_value(task, auto, tmp_path) -> float:
    stormpy = require_module("stormpy")  # only the Storm tests need it
    from vaplan.export import prism_property, to_prism

    f = tmp_path / "m.prism"
    f.write_text(to_prism(task, auto))
    prog = stormpy.parse_prism_program(str(f))
    props = stormpy.parse_properties(prism_property(task, auto), prog)
    model = stormpy.build_model(prog, props)
    res = stormpy.model_checking(model, props[0])
    return res.get_value(model.initial_states[0])


@pytest.mark.parametrize("seed", range(12))
def test_storm_agrees_on_random_tasks(seed, tmp_path):
    # group_prob=0 gives DTMCs; otherwise MDPs with minimum expected reward
    gp = 0.0 if seed % 2 == 0 else 0.5
    doc = random_task_dict(seed, n_nodes=10, n_subtasks=3, group_prob=gp)
    task = vaplan.parse_task(doc, warn=False)
    for auto in itertools.islice(itertools.chain.from_iterable(
            itertools.combinations(task.subtasks, r) for r in range(len(task.subtasks) + 1)), 4):
        ours = vaplan.expected_cost(task, auto).expected_cost
        theirs = _storm_value(task, auto, tmp_path)
        assert math.isclose(ours, theirs, rel_tol=1e-6, abs_tol=1e-6), (auto, ours, theirs)


@pytest.mark.parametrize("name", ["disinfection", "disinfection_low_performer", "bin_picking_uncluttered",
                                  "bin_picking_cluttered", "pick_and_place_vap"])
def test_storm_agrees_on_examples(name, tmp_path, examples_dir):
    task = vaplan.load_task(examples_dir / f"{name}.yaml")
    for lv in vaplan.levels(task).levels:
        ours = lv.expected_cost
        theirs = _storm_value(task, lv.autonomous, tmp_path)
        assert math.isclose(ours, theirs, rel_tol=1e-7), (lv.level, ours, theirs)


def test_compiled_form_is_cached_and_vectorised():
    task = vaplan.parse_task(random_task_dict(3, n_nodes=30, n_subtasks=4), warn=False)
    from vaplan.engine import compile_task, evaluate_vector

    assert compile_task(task) is compile_task(task)
    E = evaluate_vector(task, np.zeros(len(task.switchable), np.int8))
    assert E.shape == (30,)
