"""One owner of the parameter range rules: ``Task.with_values`` and the online planner's ``update``
raise the same errors, for every parameter kind, as a plain reference of the rules."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.errors import PlanError
from vaplan.model import check_parameter
from vaplan.testing import tasks

TASK = vaplan.loads_task("""
format: vaplan/1
name: t
start: a
subtasks: {A: one}
nodes:
  a: {subtask: A,
      autonomous: {cost: 2, next: [{to: g, p: 0.5, cost: 1}], failure_cost: 3},
      manual: {cost: 1, next: [{to: g, p: 0.9}]}}
  g: {goal: true}
""")

#: One parameter of each kind: a mode cost, an outcome's p, an outcome's cost, a failure cost.
PATHS = ("nodes.a.autonomous.cost", "nodes.a.autonomous.next[0].p", "nodes.a.autonomous.next[0].cost",
         "nodes.a.autonomous.failure_cost")
VALUES = (math.nan, math.inf, -math.inf, -1.0, -1e-300, 0.0, 1e-300, 0.5, 1.0, 1.5, 7.0)


def reference(path: str, value: float) -> str | None:
    """The rules written out plainly: the message, or ``None`` for a value that is allowed."""
    if not math.isfinite(value):
        return f"{path}: must be a finite number, got {value}"
    if path.endswith(".p"):
        return None if 0 < value <= 1 else f"{path}: must be in (0, 1], got {value:g}"
    return None if value >= 0 else f"{path}: must be >= 0, got {value:g}"


def _message(fn) -> str | None:
    try:
        fn()
    except PlanError as exc:
        return str(exc)
    return None


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("value", VALUES)
def test_with_values_and_online_update_raise_the_reference_error(path, value):
    want = reference(path, value)
    field = path.rsplit(".", 1)[1]
    assert _message(lambda: check_parameter(path, field, value)) == want
    assert _message(lambda: TASK.with_values({path: value})) == want
    planner = vaplan.OnlinePlanner(TASK)
    before = planner.levels().to_dict()
    assert _message(lambda: planner.update({path: value})) == want
    if want is not None:  # a refused update changes nothing
        assert planner.levels().to_dict() == before


@settings(max_examples=40, deadline=None)
@given(task=tasks(), pick=st.integers(0, 10_000),
       value=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(VALUES)))
def test_random_tasks_every_parameter_kind(task, pick, value):
    params = [p for p, _ in task.parameters() if not (p.endswith(".p") and 0 < value <= 1)]
    path = params[pick % len(params)]
    want = reference(path, value)
    assert _message(lambda: task.with_values({path: value})) == want
    assert _message(lambda: vaplan.OnlinePlanner(task).update({path: value})) == want
