"""OnlinePlanner on tasks with modes of their own: after every update the levels and the optimum
equal the generalised ladder and optimum of the updated task, computed afresh (property test, with
and without loops)."""

from __future__ import annotations

import pathlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.analysis import OnlinePlanner
from vaplan.errors import PlanError
from vaplan.model import parse_task
from vaplan.testing import random_modes_dict

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


def _new_value(path: str, old: float, factor: float) -> float:
    return min(1.0, max(1e-6, old * factor)) if path.endswith(".p") else old * factor


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    loops=st.sampled_from([0.0, 0.3]),
    steps=st.lists(st.tuples(st.integers(0, 10_000), st.floats(0.2, 1.8), st.integers(1, 3)), min_size=1, max_size=6),
)
def test_online_over_modes_equals_a_fresh_ladder_and_optimum(seed, loops, steps):
    try:
        task = parse_task(random_modes_dict(seed, n_nodes=9, n_subtasks=3, group_prob=0.3, loop_prob=loops), warn=False)
        vaplan.levels(task)
    except (PlanError, vaplan.TaskFormatError):
        return  # a loop no plan leaves: refused alike
    planner = OnlinePlanner(task)
    assert planner.levels() == vaplan.levels(task)
    paths = [p for p, _ in task.parameters()]
    for pick, factor, batch in steps:
        chosen = [paths[(pick + 7 * j) % len(paths)] for j in range(batch)]
        values = {p: _new_value(p, planner.get(p), factor) for p in chosen}
        try:
            expected_task = planner.task.with_values(values)
        except PlanError:
            with pytest.raises(PlanError):
                planner.update(values)
            continue
        planner.update(values)
        assert planner.task == expected_task
        assert planner.levels() == vaplan.levels(expected_task)
        assert planner.optimum() == vaplan.optimum(expected_task)
        for method in ("exhaustive",):
            assert planner.optimum(method) == vaplan.optimum(expected_task, method)


def test_online_over_modes_on_the_scenes_example():
    """The disinfection cell with a second P1 module and an assisted P6: a cost change of the
    assisted module re-plans as a fresh ladder does, and a bad value changes nothing."""
    task = vaplan.load_task(EXAMPLES / "disinfection_scenes.yaml")
    planner = OnlinePlanner(task)
    path = next(p for p, _ in task.parameters() if ".assisted." in p and p.endswith(".cost"))
    planner.update({path: planner.get(path) * 3})

    want = task.with_values({path: planner.get(path)})
    assert planner.levels() == vaplan.levels(want)
    assert planner.optimum() == vaplan.optimum(want)
    before = planner.levels()
    with pytest.raises(PlanError):
        planner.update({path: -1.0})
    assert planner.levels() == before
