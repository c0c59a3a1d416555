"""The planners on task graphs with loops: against plainly written references and hand-made cases."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from types import MappingProxyType

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.engine import compile_task, ties
from vaplan.engine.reference import reference_values
from vaplan.planners.optimum import repeated_subtasks
from vaplan.testing import random_task_dict, tasks

SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _same(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=1e-8, abs_tol=1e-8)


def ref(task, auto) -> tuple[float, float]:
    E, P = reference_values(task, auto)
    return E[task.start], P[task.start]


def reference_ladder(task):
    auto: list[str] = []
    out = [(None, *ref(task, auto))]
    remaining = list(task.switchable)
    while remaining:
        best = None
        for s in remaining:
            c, p = ref(task, auto + [s])
            if best is None or (c < best[1] and not ties(c, best[1])):
                best = (s, c, p)
        auto.append(best[0])
        remaining.remove(best[0])
        out.append(best)
    return out


def reference_optimum(task) -> float:
    sw = list(task.switchable)
    return min(ref(task, [s for s, on in zip(sw, bits, strict=True) if on])[0]
               for bits in itertools.product((0, 1), repeat=len(sw)))


@SETTINGS
@given(task=tasks(max_nodes=9, max_subtasks=4, group_prob=0.3, loop_prob=0.4))
def test_ladder_on_loops_matches_plain_alg_3_1(task):
    res = vaplan.levels(task)
    expect = reference_ladder(task)
    for lv, (sw, c, p) in zip(res.levels, expect, strict=True):
        assert lv.switched == sw
        assert _same(lv.expected_cost, c), (lv, c)
        assert _same(lv.success_probability, p), (lv, p)
    json.dumps(res.to_dict(), allow_nan=False)


@SETTINGS
@given(task=tasks(max_nodes=9, max_subtasks=4, group_prob=0.3, loop_prob=0.4))
def test_optimum_on_loops_is_exact(task):
    best = reference_optimum(task)
    methods = ["auto", "branch_and_bound", "exhaustive"]
    if not repeated_subtasks(compile_task(task)):
        methods.append("bellman")
    for method in methods:
        res = vaplan.optimum(task, method=method)
        assert _same(res.expected_cost, best), (method, res, best)
        c, p = ref(task, res.autonomous)
        assert _same(res.expected_cost, c) and _same(res.success_probability, p)
    json.dumps(vaplan.optimum(task).to_dict(), allow_nan=False)


def _restarting(task: vaplan.Task, *, to: str | None = "start", cost: float | None = None) -> vaplan.Task:
    """Every failure restarts the task (``failure_to: start``; ``to=None``: every failure ends the
    task, the flat model); the failure cost (``cost``, default as in the file) is the recovery."""
    dest = task.start if to == "start" else to
    nodes = {}
    for nid, node in task.nodes.items():
        modes = {}
        for name, m in node.modes.items():
            groups = tuple(dataclasses.replace(g, failure_to=dest, failure_cost=g.failure_cost if cost is None else cost)
                           for g in m.groups)
            modes[name] = dataclasses.replace(m, groups=groups)
        nodes[nid] = dataclasses.replace(node, modes=MappingProxyType(modes))
    return dataclasses.replace(task, nodes=MappingProxyType(nodes))


def test_failing_fast_is_never_optimal_once_failure_restarts(examples_dir):
    example = vaplan.load_task(examples_dir / "bin_picking_cluttered.yaml")
    example = example.with_values({"nodes.select.autonomous.next[0].p": 0.000001})
    # the file as it was before failures went somewhere: every failure ends the task at 10 s
    flat = _restarting(example, to=None, cost=10.0)
    # with a flat failure cost, failing fast at P3 looks cheap (the planner rewards failure) ...
    assert "P3" in vaplan.optimum(flat).autonomous
    # ... once failure restarts, the time to finish counts and P3 autonomous never pays
    task = _restarting(flat)
    assert task.cyclic
    # ... and so with the file's own failure transitions (back to the imaging pose, then S)
    assert "P3" not in vaplan.optimum(example).autonomous
    best = vaplan.optimum(task)
    assert "P3" not in best.autonomous
    assert best.success_probability == pytest.approx(1.0)
    assert best.expected_cost == pytest.approx(reference_optimum(task), rel=1e-9)
    ladder = vaplan.levels(task)
    # P3 runs only behind an autonomous P1 (the `select` node): no optimal level runs both
    assert not {"P1", "P3"} <= set(ladder.optimal.autonomous)
    assert ladder.levels[-1].expected_cost > 1e6  # a one-in-a-million module, restarted until it works
    for method in ("branch_and_bound", "exhaustive"):
        assert vaplan.optimum(task, method=method).expected_cost == pytest.approx(best.expected_cost, rel=1e-9)


TRAP = """
name: trap
start: a
subtasks: {P1: pick, P2: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 0, next: [{to: b, p: 1}]}, manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {cost: 1, next: [{to: a, p: 1}]}, manual: {cost: 2, next: [{to: g, p: 0.5}], failure_to: b}}
  g: {goal: true}
"""


def test_a_never_finishing_plan_is_reported_by_every_planner():
    task = vaplan.loads_task(TRAP)
    ladder = vaplan.levels(task)
    costs = [lv.expected_cost for lv in ladder.levels]
    # level 1 switches P1 (E = 4), level 2 must take P2 too: a -> b -> a forever
    assert costs[1] == pytest.approx(4.0) and costs[2] == math.inf
    assert ladder.levels[2].success_probability == 0.0
    assert ladder.to_dict()["levels"][2]["expected_cost"] is None
    assert not ladder.convex and ladder.optimal_level == 1
    best = vaplan.optimum(task)
    assert best.autonomous == ("P1",) and best.expected_cost == pytest.approx(4.0)


def test_when_every_plan_never_finishes_the_optimum_says_so():
    task = vaplan.loads_task("""
name: stuck
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: a, p: 1}]}, manual: {cost: 2, next: [{to: a, p: 1}]}}
  g: {goal: true}
""", warn=False)
    for method in ("auto", "branch_and_bound", "exhaustive", "bellman"):
        res = vaplan.optimum(task, method=method)
        assert res.expected_cost == math.inf and res.success_probability == 0.0
        assert res.to_dict()["expected_cost"] is None


def test_vap_on_a_restarting_chain():
    task = vaplan.loads_task("""
name: chain
start: a
subtasks: {X: x, Y: y}
nodes:
  a: {subtask: X, autonomous: {cost: 1, next: [{to: b, p: 0.5}], failure_to: a},
      manual: {cost: 3, next: [{to: b, p: 1}]}}
  b: {subtask: Y, autonomous: {cost: 2, next: [{to: g, p: 0.8}], failure_to: a},
      manual: {cost: 4, next: [{to: g, p: 0.9}], failure_to: a}}
  g: {goal: true}
""")
    res = vaplan.vap(task)
    for lv in res.levels:
        assert lv.success_probability == pytest.approx(1.0)  # every failure restarts: it finishes
        assert lv.expected_cost == pytest.approx(ref(task, lv.autonomous)[0])


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 10), k=st.integers(1, 4))
def test_ladder_with_restarts_and_retries_matches_plain_alg_3_1(seed, n, k):
    """Restarts to the start and retries in place: the ladder's cut-at-the-start scoring."""
    import numpy as np

    from vaplan.engine.kernels import restart_cut

    doc = random_task_dict(seed, n_nodes=n, n_subtasks=k, group_prob=0.0)
    rng = np.random.default_rng(seed)
    for nid, node in doc["nodes"].items():
        for key in ("fixed", "autonomous", "manual"):
            if key in node and rng.random() < 0.6:
                node[key]["failure_to"] = doc["start"] if rng.random() < 0.6 else nid
    task = vaplan.parse_task(doc, warn=False)
    assert restart_cut(compile_task(task)) is not None or not task.cyclic
    from vaplan.engine import _scorer

    expect = reference_ladder(task)
    for dense in (0.0, float("inf")):  # every candidate in one sweep, region scoring
        old, _scorer.DENSE_FRACTION = _scorer.DENSE_FRACTION, dense
        try:
            res = vaplan.levels(task)
        finally:
            _scorer.DENSE_FRACTION = old
        for lv, (sw, c, p) in zip(res.levels, expect, strict=True):
            assert lv.switched == sw
            assert _same(lv.expected_cost, c) and _same(lv.success_probability, p)
    naive = vaplan.levels(task, method="naive")
    assert [lv.switched for lv in naive.levels] == [lv.switched for lv in res.levels]
