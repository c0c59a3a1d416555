"""The ladder's dense scorer (every candidate's values as columns, kept across levels) gives each
candidate the bits of a full evaluation of its plan, and each level the bits of a full E and P."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vaplan.engine import _scorer, compile_task, evaluate_plan
from vaplan.engine import kernels as K
from vaplan.testing import tasks

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _full(ct, plan) -> float:
    E = np.empty(ct.n_nodes)
    K.evaluate(ct.arrays, plan, E)
    return float(E[ct.start])


def _dense(ct):
    """The scorer with every candidate kept as columns, whatever their regions cover."""
    old, _scorer.DENSE_FRACTION = _scorer.DENSE_FRACTION, 0.0
    try:
        return _scorer.ladder_scorer(ct)
    finally:
        _scorer.DENSE_FRACTION = old


@SETTINGS
@given(task=tasks(max_nodes=12, max_subtasks=5, group_prob=0.4), order=st.randoms(use_true_random=False))
def test_dense_scores_and_levels_are_full_evaluations(task, order):
    ct = compile_task(task)
    if ct.cyclic or not ct.switchable:
        return
    sc = _dense(ct)
    assert sc.dense
    k = len(ct.switchable)
    plan = np.zeros(k, np.int8)
    remaining = list(range(k))
    E0, P0 = evaluate_plan(ct, plan)
    assert sc.level(plan) == (float(E0[ct.start]), float(P0[ct.start]))
    while remaining:
        cand = np.asarray(remaining, np.int64)
        got = sc.scores(plan, cand)
        for s, v in zip(cand.tolist(), got.tolist(), strict=True):
            p = plan.copy()
            p[s] = 1
            assert v == _full(ct, p) or (np.isnan(v) and np.isnan(_full(ct, p)))
        s = order.choice(remaining)  # any order of commits, not only the greedy one
        plan[s] = 1
        remaining.remove(s)
        sc.commit(plan, s)
        E, P = evaluate_plan(ct, plan)
        e, pr = sc.level(plan)
        assert e == float(E[ct.start]) and pr == float(P[ct.start])


@SETTINGS
@given(task=tasks(max_nodes=10, max_subtasks=4))
def test_dense_scores_out_of_order_are_rebuilt(task):
    """A call with another plan or other candidates than the columns hold rebuilds them."""
    ct = compile_task(task)
    if ct.cyclic or len(ct.switchable) < 2:
        return
    sc = _dense(ct)
    k = len(ct.switchable)
    plan = np.zeros(k, np.int8)
    sc.scores(plan, np.arange(k, dtype=np.int64))
    plan[1] = 1  # not committed
    got = sc.scores(plan, np.asarray([0], np.int64))
    p = plan.copy()
    p[0] = 1
    assert got[0] == _full(ct, p)
