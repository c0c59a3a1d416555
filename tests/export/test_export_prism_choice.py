"""The whole task as one PRISM MDP whose choices are the plans (``to_prism_choice``,
``vaplan export --to prism --modes all``): Storm's minimum expected reward is vaplan's exact optimum
over every plan, on random files with several modes and with two, with and without loops."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings

import vaplan
from support import require_module
from vaplan.cli import main
from vaplan.export.prism import PROPERTY_MIN, to_prism, to_prism_choice
from vaplan.model import choices
from vaplan.testing import modes_tasks, tasks


def storm_min(text: str, path) -> tuple[float, dict[str, str]]:
    """Storm's ``R{"cost"}min`` from the initial state and the plan its minimising scheduler picks
    (the ``pick<j>_<mode>`` actions on the way from the initial state)."""
    stormpy = require_module("stormpy")
    from stormpy.environments import Environment, MinMaxMethod

    path.write_text(text)
    prog = stormpy.parse_prism_program(str(path))
    props = stormpy.parse_properties(PROPERTY_MIN, prog)
    opts = stormpy.BuilderOptions([p.get_raw_formula() for p in props])
    opts.set_build_choice_labels(True)
    model = stormpy.build_model(prog, options=opts)
    env = Environment()
    env.solver().native().precision = stormpy.Rational(1e-12) if hasattr(stormpy, "Rational") else 1e-12
    env.solver().min_max().method = MinMaxMethod.POLICY_ITERATION
    res = stormpy.model_checking(model, props[0], environment=env, extract_scheduler=True)
    state = model.initial_states[0]
    value = float(res.get_value(state))
    picked: dict[str, str] = {}
    if math.isinf(value):
        return value, picked
    scheduler = res.get_scheduler()
    while True:
        row = model.get_choice_index(state, scheduler.get_choice(state).get_deterministic_choice())
        labels = [lb for lb in model.choice_labeling.get_labels_of_choice(row) if lb.startswith("pick")]
        if not labels:
            return value, picked
        j, mode = labels[0][4:].split("_", 1)
        picked[j] = mode
        (entry,) = list(model.transition_matrix.get_row(row))
        state = entry.column


def close(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


def check(task, tmp_path):
    best = vaplan.optimum(task)
    value, picked = storm_min(to_prism_choice(task), tmp_path / "m.prism")
    assert close(value, best.expected_cost), (value, best.expected_cost)
    if not math.isinf(value):  # the scheduler's plan is an optimal one
        names = list(choices(task))
        plan = {names[int(j)]: m for j, m in picked.items()}
        assert set(plan) == set(names)
        assert close(vaplan.expected_cost(task, modes=plan).expected_cost, best.expected_cost)


HEALTH = [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]


@settings(max_examples=25, deadline=None, suppress_health_check=HEALTH)
@given(task=modes_tasks(max_nodes=7, group_prob=0.3))
def test_storms_minimum_is_the_optimum_over_several_modes(task, tmp_path):
    check(task, tmp_path)


@settings(max_examples=25, deadline=None, suppress_health_check=HEALTH)
@given(task=modes_tasks(max_nodes=7, group_prob=0.3, loop_prob=0.3))
def test_storms_minimum_is_the_optimum_over_several_modes_with_loops(task, tmp_path):
    check(task, tmp_path)


@settings(max_examples=25, deadline=None, suppress_health_check=HEALTH)
@given(task=tasks(max_nodes=8, max_subtasks=3, group_prob=0.4, loop_prob=0.3))
def test_storms_minimum_is_the_optimum_on_two_mode_files(task, tmp_path):
    check(task, tmp_path)


# P1 labels x and y; the start reaches one of them at random. x is cheap autonomous, y cheap manual:
# a mode chosen at P1's first visit would take each node's cheaper one (E = 0.5 x 1 + 0.5 x 1 = 1),
# no plan can (both plans cost 0.5 x 1 + 0.5 x 9 = 5).
SPLIT = """
name: split
start: s
subtasks: {P1: find}
nodes:
  s: {fixed: {cost: 0, next: [{to: x, p: 0.5}, {to: y, p: 0.5}]}}
  x: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 1}]}, manual: {cost: 9, next: [{to: g, p: 1}]}}
  y: {subtask: P1, autonomous: {cost: 9, next: [{to: g, p: 1}]}, manual: {cost: 1, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_the_plan_is_chosen_before_the_first_outcome(tmp_path):
    task = vaplan.loads_task(SPLIT)
    value, picked = storm_min(to_prism_choice(task), tmp_path / "m.prism")
    assert value == pytest.approx(5.0) == vaplan.optimum(task).expected_cost
    assert picked in ({"0": "manual"}, {"0": "autonomous"})  # the two plans tie


GRADED = """
name: graded
modes: {manual: 0, assisted: 0.5, autonomous: 1}
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.7}], failure_cost: 1, failure_to: a},
      assisted: {cost: 3, next: [{to: b, p: 0.85}], failure_cost: 1, failure_to: a},
      manual: {cost: 4, next: [{to: b, p: 0.95}], failure_cost: 2}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.6}], failure_cost: 4, failure_to: a},
      manual: {cost: 5, next: [{to: c, p: 0.9}], failure_cost: 1}}
  c: {subtask: P1, assisted: {cost: 1.5, next: [{to: g, p: 0.85}], failure_cost: 2},
      manual: {cost: 2, next: [{to: g, p: 0.9}], failure_cost: 3, failure_to: c}}
  g: {goal: true}
"""


def test_each_node_runs_its_nearest_mode_under_each_choice():
    text = to_prism_choice(vaplan.loads_task(GRADED))
    # c (P1 again) offers manual and assisted: P1=autonomous runs assisted there (nearest to 1)
    assert "  [n2_assisted_g0] k=2 & s=2 & (m0=1 | m0=2) -> " in text
    assert "  [n2_manual_g0] k=2 & s=2 & (m0=0) -> " in text
    # b offers manual and autonomous: P2's choices are exactly those, no guard beyond its own
    assert "  [n1_manual_g0] k=2 & s=1 & (m1=0) -> " in text
    assert "  m0 : [0..2] init 0; // P1: 0 manual, 1 assisted, 2 autonomous" in text


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_the_cli_writes_the_choice_model_and_refuses_a_plan_beside_it(capsys, tmp_path):
    f = tmp_path / "graded.yaml"
    f.write_text(GRADED)
    code, out, _ = run(capsys, "export", str(f), "--to", "prism", "--modes", "all")
    assert code == 0 and out == to_prism_choice(vaplan.load_task(str(f)))
    code, out, _ = run(capsys, "export", str(f), "--to", "prism", "--plan", "P1=assisted")
    assert code == 0 and out == to_prism(vaplan.model.fixed_view(vaplan.load_task(str(f)), {"P1": "assisted"},
                                                                 keep_names=True))
    for extra, msg in ((["--plan", "P1=assisted"], "--modes: give --plan or --modes all, not both"),
                       (["--optimal"], "--modes: give --optimal or --modes all, not both"),
                       (["--groups", "followed"], "--groups: --groups followed needs one plan")):
        code, out, err = run(capsys, "export", str(f), "--to", "prism", "--modes", "all", *extra)
        assert code == 2 and out == ""
        assert err.startswith(f"vaplan: error: {f}: {msg}") and err.count("\n") == 1, err
    code, _, err = run(capsys, "export", str(f), "--to", "dot", "--modes", "all")
    assert code == 2 and f"{f}: --modes: --modes all applies to --to prism" in err
