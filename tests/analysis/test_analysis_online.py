"""OnlinePlanner: incremental results equal a full recomputation (property test)."""

from __future__ import annotations

import pathlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.analysis import OnlinePlanner
from vaplan.engine import ties
from vaplan.errors import PlanError
from vaplan.testing import random_chain_task

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


def assert_same_optimum(got, task):
    """Bellman results are bit-equal to a fresh run; with repeated subtasks (warm-started branch and
    bound) any optimal plan is acceptable: same expected cost within the tie rule, and the plan's own
    cost (a full re-evaluation) is that cost."""
    fresh = vaplan.optimum(task)
    if fresh.method == "bellman":
        assert got == fresh
        return
    assert got.method == fresh.method
    assert ties(got.expected_cost, fresh.expected_cost), (got, fresh)
    assert vaplan.expected_cost(task, autonomous=got.autonomous).expected_cost == got.expected_cost
    exact = vaplan.optimum(task, method="exhaustive").expected_cost
    assert ties(got.expected_cost, exact)


def _new_value(path: str, old: float, factor: float) -> float:
    return min(1.0, max(1e-6, old * factor)) if path.endswith(".p") else old * factor


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    one=st.booleans(),
    grouped=st.sampled_from([0.0, 0.4]),
    keep=st.booleans(),
    steps=st.lists(st.tuples(st.integers(0, 10_000), st.floats(0.2, 1.8), st.integers(1, 3)), min_size=1, max_size=8),
)
def test_online_equals_full_recomputation(seed, one, grouped, keep, steps):
    task = random_chain_task(25, 5, seed=seed, one_node_per_subtask=one, grouped_fraction=grouped)
    planner = OnlinePlanner(task, keep_rows=keep)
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
        assert planner.levels() == vaplan.levels(expected_task)
        assert_same_optimum(planner.optimum(), expected_task)
        assert planner.task == expected_task


def test_online_example_and_errors():
    task = vaplan.load_task(EXAMPLES / "disinfection.yaml")
    planner = OnlinePlanner(task)
    assert planner.levels() == vaplan.levels(task)
    path = "nodes.track.autonomous.next[0].p"
    planner.update({path: 0.05})
    assert planner.get(path) == 0.05
    changed = task.with_values({path: 0.05})
    assert planner.levels() == vaplan.levels(changed)
    assert planner.optimum() == vaplan.optimum(changed)
    before = planner.levels()
    with pytest.raises(PlanError, match="must be in"):
        planner.update({path: 1.5})
    with pytest.raises(PlanError, match="not a parameter path|no such"):
        planner.update({"nodes.nope.manual.cost": 1.0})
    assert planner.levels() == before  # a rejected update changes nothing
    # a batch with one bad entry is rejected as a whole
    with pytest.raises(PlanError):
        planner.update({"nodes.track.manual.cost": 3.0, "nodes.track.manual.next[0].p": -1})
    assert planner.get("nodes.track.manual.cost") == task.get("nodes.track.manual.cost")


def test_online_branch_and_bound_task_matches():
    task = random_chain_task(30, 4, seed=11, one_node_per_subtask=False)
    planner = OnlinePlanner(task)
    planner.update([("nodes.n3.fixed.cost", 9.0)] if "n3" in task.nodes and task.nodes["n3"].kind == "fixed"
                   else [(next(p for p, _ in task.parameters()), 2.0)])
    assert_same_optimum(planner.optimum(), planner.task)
    assert planner.optimum(method="exhaustive") == vaplan.optimum(planner.task, method="exhaustive")


def test_online_repeated_optimum_skips_bounds_and_searches():
    """Many single updates on a repeated-subtask task: every result is exact, and the three
    incremental paths are counted (here the warm-started search does the work)."""
    import numpy as np

    task = random_chain_task(40, 6, seed=5, one_node_per_subtask=False, switchable_fraction=0.5)
    planner = OnlinePlanner(task)
    paths = [p for p, _ in task.parameters()]
    rng = np.random.default_rng(1)
    for _ in range(60):
        path = paths[rng.integers(len(paths))]
        factor = float(rng.uniform(0.3, 0.99)) if path.endswith(".p") else float(rng.uniform(0.3, 1.7))
        planner.update({path: _new_value(path, planner.get(path), factor)})
        assert_same_optimum(planner.optimum(), planner.task)
    stats = planner.optimum_stats
    assert stats["searched"] > 0 and sum(stats.values()) == 60, stats
