"""Uncertainty on tasks with modes of their own: the samples cover every mode's parameters in the
engine's layout, each level's samples are its plan evaluated on the sample's arrays by the engine,
and the per-sample optimum is the exhaustive one over the product of the modes."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.analysis import uncertainty
from vaplan.analysis.uncertainty import _draw
from vaplan.engine import ties
from vaplan.engine._modes import compile_modes
from vaplan.errors import PlanError
from vaplan.model import parse_task
from vaplan.planners.modes import ladder_of, mode_ladder, optimum_of
from vaplan.testing import random_modes_dict

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _fitted(doc: dict, n: int) -> dict:
    """Every mode of every node annotated with ``n`` executions (its groups' Dirichlets)."""
    for node in doc["nodes"].values():
        for key, mode in node.items():
            if isinstance(mode, dict) and key not in ("goal",):
                mode["n"] = n
    return doc


def _one_node_each(doc: dict) -> dict:
    """Every assignable node its own subtask (the per-sample optimum is then the relaxation)."""
    subs = {}
    for nid, node in doc["nodes"].items():
        if "subtask" in node:
            node["subtask"] = f"u_{nid}"
            subs[node["subtask"]] = ""
    doc["subtasks"] = subs
    return doc


def _task(seed: int, loops: float, n: int | None, one: bool = False):
    doc = random_modes_dict(seed, n_nodes=8, n_subtasks=3, group_prob=0.3, loop_prob=loops)
    if one:
        doc = _one_node_each(doc)
    task = parse_task(_fitted(doc, n) if n else doc, warn=False)
    vaplan.levels(task)  # refuses a loop no plan leaves, as uncertainty would
    return task


def _repriced(mc, mcost, gc, op):
    base = mc.base.repriced(mode_cost=mcost, group_const=gc, out_p=op)
    now = dataclasses.replace(mc, base=base)
    if mc.base.cyclic:
        now.__dict__["loops"] = mc.loops
    return now


@SETTINGS
@given(seed=st.integers(0, 10_000), loops=st.sampled_from([0.0, 0.3]), one=st.booleans())
def test_exact_numbers_sample_as_the_point_estimates(seed, loops, one):
    try:
        task = _task(seed, loops, None, one)
    except (PlanError, vaplan.TaskFormatError):
        return
    mc = compile_modes(task)
    mcost, op, _, _ = _draw(task, mc.base.ids, 3, 0, every_mode=True)
    assert (mcost == mc.base.mode_cost).all()  # the engine's layout (a failure mass to rounding)
    assert np.abs(op - mc.base.out_p).max(initial=0.0) <= 1e-12
    res = uncertainty(task, samples=5)
    ladder = mode_ladder(task)
    assert res.level_modes == tuple(lv.modes for lv in ladder)
    for L, lv in enumerate(ladder):
        assert all(c == lv.expected_cost or ties(c, lv.expected_cost) for c in res.level_costs[:, L])
    d = res.to_dict()
    assert [row["modes"] for row in d["levels"]] == [lv.modes for lv in ladder]
    assert (res.p_plan_optimal is not None) == (one and not task.cyclic and bool(mc.k))
    if res.p_plan_optimal is not None:
        best = vaplan.optimum(task)
        ((plan, share),) = res.p_plan_optimal.items()
        assert share == 1.0
        assert ties(vaplan.expected_cost(task, modes=dict(plan)).expected_cost, best.expected_cost)


@SETTINGS
@given(seed=st.integers(0, 10_000), loops=st.sampled_from([0.0, 0.3]), one=st.booleans())
def test_each_sample_is_the_engine_on_the_sampled_arrays(seed, loops, one):
    try:
        task = _task(seed, loops, 12, one)
    except (PlanError, vaplan.TaskFormatError):
        return
    from vaplan.engine import kernels as AK

    mc = compile_modes(task)
    samples = 6
    res = uncertainty(task, samples=samples, seed=4)
    mcost, op, oc, gf = _draw(task, mc.base.ids, samples, 4 * 1_000_003, every_mode=True)
    gc = np.empty((samples, len(mc.base.group_const)))
    AK.group_constants(op, oc, gf, mc.base.group_o0, mc.base.fail_out, gc)
    ladder = mode_ladder(task)
    for r in range(samples):
        now = _repriced(mc, mcost[r], gc[r], op[r])
        for L, lv in enumerate(ladder):
            e, p = now.evaluate(mc.plan_index(lv.modes))
            got = res.level_costs[r, L]
            assert got == e or ties(got, e) or abs(got - e) <= 1e-9, (r, L, got, e)
            assert abs(res.level_success[r, L] - min(1.0, max(0.0, p))) <= 1e-9
        if res.p_plan_optimal is not None:
            exact = optimum_of(task, now, "exhaustive")["expected_cost"]
            assert any(ties(now.evaluate(mc.plan_index(dict(plan)), success=False)[0], exact) or
                       abs(now.evaluate(mc.plan_index(dict(plan)), success=False)[0] - exact) <= 1e-9
                       for plan in res.p_plan_optimal)
    if res.p_plan_optimal is not None:
        assert abs(sum(res.p_plan_optimal.values()) - 1.0) <= 1e-9
        assert res.expected_regret is not None and res.expected_regret >= -1e-9
    assert ladder_of(task, mc)[0].modes == ladder[0].modes


def test_two_mode_results_keep_their_json():
    task = vaplan.load_task(vaplan.__path__[0] + "/examples/disinfection.yaml")
    d = uncertainty(task, samples=20).to_dict()
    assert all("modes" not in row for row in d["levels"])
    assert all(set(p) == {"autonomous", "p_optimal"} for p in d["plans"])
