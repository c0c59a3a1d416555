"""VAP+ ladder, exact optimum and VAP against plainly written references."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.engine import ties
from vaplan.engine.reference import reference_expected_costs
from vaplan.planners import is_convex, optimal_level
from vaplan.testing import random_task_dict, tasks

SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def ref_cost(task, auto) -> float:
    return reference_expected_costs(task, auto)[task.start]


def reference_ladder(task) -> list[tuple[str | None, float]]:
    """Alg. 3.1 read plainly: try every still-manual subtask, keep the lowest (earliest on ties)."""
    auto: list[str] = []
    out = [(None, ref_cost(task, auto))]
    remaining = list(task.switchable)
    while remaining:
        best, best_c = None, None
        for s in remaining:
            c = ref_cost(task, auto + [s])
            if best_c is None or (c < best_c and not ties(c, best_c)):
                best, best_c = s, c
        auto.append(best)
        remaining.remove(best)
        out.append((best, best_c))
    return out


def reference_optimum(task) -> float:
    sw = list(task.switchable)
    return min(ref_cost(task, [s for s, on in zip(sw, bits, strict=True) if on])
               for bits in itertools.product((0, 1), repeat=len(sw)))


@pytest.mark.parametrize("dense_fraction", [0.0, float("inf")], ids=["full-scoring", "region-scoring"])
@SETTINGS
@given(task=tasks(max_nodes=10, max_subtasks=5))
def test_ladder_matches_plain_alg_3_1(task, dense_fraction):
    from vaplan.engine import _scorer

    old, _scorer.DENSE_FRACTION = _scorer.DENSE_FRACTION, dense_fraction
    try:
        res = vaplan.levels(task)
    finally:
        _scorer.DENSE_FRACTION = old
    ref = reference_ladder(task)
    assert len(res.levels) == len(task.switchable) + 1
    for lv, (sw, c) in zip(res.levels, ref, strict=True):
        assert lv.switched == sw
        assert lv.expected_cost == pytest.approx(c, rel=1e-9, abs=1e-9)
    # invariants: one new subtask per level, autonomous in declaration order, all at the top
    for a, b in itertools.pairwise(res.levels):
        assert set(b.autonomous) - set(a.autonomous) == {b.switched}
    order = list(task.subtasks)
    for lv in res.levels:
        assert list(lv.autonomous) == sorted(lv.autonomous, key=order.index)
    assert set(res.levels[-1].autonomous) == set(task.switchable)
    naive = vaplan.levels(task, method="naive")
    assert [lv.switched for lv in naive.levels] == [lv.switched for lv in res.levels]
    assert naive.costs == pytest.approx(res.costs, rel=1e-9, abs=1e-9)


@SETTINGS
@given(task=tasks(max_nodes=10, max_subtasks=5, group_prob=0.3))
def test_optimum_is_exact_and_below_every_level(task):
    ref = reference_optimum(task)
    for method in ("auto", "branch_and_bound", "exhaustive"):
        best = vaplan.optimum(task, method=method)
        assert best.expected_cost == pytest.approx(ref, rel=1e-9, abs=1e-9), method
        assert ref_cost(task, best.autonomous) == pytest.approx(best.expected_cost, rel=1e-9, abs=1e-9)
        assert best.method in (("bellman", "branch_and_bound") if method == "auto" else (method,))
    for lv in vaplan.levels(task).levels:
        assert best.expected_cost <= lv.expected_cost + 1e-9 * max(1, abs(lv.expected_cost))


def test_bellman_needs_unique_subtasks():
    doc = random_task_dict(5, n_nodes=12, n_subtasks=2, single_mode_prob=0.0, fixed_prob=0.0)
    task = vaplan.parse_task(doc, warn=False)
    with pytest.raises(vaplan.PlanError, match="branch_and_bound"):
        vaplan.optimum(task, method="bellman")
    assert vaplan.optimum(task).method == "branch_and_bound"
    with pytest.raises(vaplan.PlanError, match="choose from"):
        vaplan.optimum(task, method="simplex")


@pytest.mark.parametrize("seed", range(6))
def test_bellman_on_unique_subtasks(seed):
    doc = random_task_dict(seed, n_nodes=14, n_subtasks=13, single_mode_prob=0.0)
    # give every assignable node its own subtask
    for i, (_nid, node) in enumerate(doc["nodes"].items()):
        if "subtask" in node:
            node["subtask"] = f"s{i % 13}"
    task = vaplan.parse_task(doc, warn=False)
    best = vaplan.optimum(task)
    assert best.expected_cost == pytest.approx(reference_optimum(task), rel=1e-9)


def test_optimal_level_and_convexity_rules():
    assert optimal_level([5, 3, 3, 4]) == 2  # highest level among ties with the minimum
    assert optimal_level([5, 3, 3 * (1 + 1e-12), 4]) == 2
    assert optimal_level([1, 2, 3]) == 0
    assert is_convex([3, 1, 0, 1, 3])
    assert not is_convex([3, 1, 2, 1, 3])
    assert is_convex([1.0, 1.0])


def test_ties_go_to_the_earlier_declared_subtask():
    t = vaplan.loads_task("""
name: tie
start: a
subtasks: {B: second declared first, A: a}
nodes:
  a: {subtask: A, autonomous: {cost: 1, next: [{to: b, p: 1}]}, manual: {cost: 2, next: [{to: b, p: 1}]}}
  b: {subtask: B, autonomous: {cost: 1, next: [{to: g, p: 1}]}, manual: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
""")
    res = vaplan.levels(t)
    assert [lv.switched for lv in res.levels] == [None, "B", "A"]
    assert res.levels[2].autonomous == ("B", "A")  # declaration order


def test_levels_json_shape(examples_dir):
    task = vaplan.load_task(examples_dir / "bin_picking_cluttered.yaml")
    d = vaplan.levels(task).to_dict()
    assert list(d) == ["task", "units", "subtasks", "fixed", "levels", "optimal_level", "convex", "semantics",
                     "global_optimum", "greedy_gap"]
    assert d["semantics"] == "finish"
    assert d["global_optimum"] is None and d["greedy_gap"] is None  # levels() computes no optimum unless asked
    assert d["subtasks"] == ["P1", "P2", "P3", "P4", "P5"]
    assert d["levels"][0] == {"level": 0, "switched": None, "autonomous": [], "expected_cost": d["levels"][0]["expected_cost"],
                              "success_probability": vaplan.expected_cost(task).success_probability,
                              "modes": {s: "manual" for s in task.switchable}}


# -- VAP (Ch. 2) -------------------------------------------------------------------------------
CHAIN = """
name: chain
start: S
subtasks: {X: x, Y: y, Z: z}
nodes:
  S: {fixed: {cost: 1, next: [{to: a, p: 1, cost: 2}]}}
  a: {subtask: X, autonomous: {cost: 1, next: [{to: b, p: 0.8}], failure_cost: 10},
      manual: {cost: 4, next: [{to: b, p: 0.95}], failure_cost: 10}}
  b: {subtask: Y, autonomous: {cost: 2, next: [{to: c, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: c, p: 0.99}], failure_cost: 10}}
  c: {subtask: Z, autonomous: {cost: 1, next: [{to: G, p: 0.8}], failure_cost: 10},
      manual: {cost: 3, next: [{to: G, p: 1}], failure_cost: 10}}
  G: {goal: true}
"""


def test_vap_levels_follow_eq_2_5_to_2_7():
    task = vaplan.loads_task(CHAIN)
    res = vaplan.vap(task)
    assert res.ranking == ("Y", "X", "Z")  # p: Y .9, X .8 (declared before Z), Z .8
    lv1 = res.levels[1]
    assert lv1.autonomous == ("Y",)
    assert lv1.success_probability == pytest.approx(0.95 * 0.9 * 1.0)
    assert lv1.total_cost == pytest.approx(4 + 2 + 3)  # module costs only
    assert lv1.expected_cost == pytest.approx(ref_cost(task, ["Y"]))
    assert res.levels[3].autonomous == ("X", "Y", "Z")
    assert lv1.one_pass_probability == pytest.approx(0.95 * 0.9 * 1.0)  # Eq. 2.6 over the subtasks
    assert res.to_dict()["levels"][0] == {"level": 0, "autonomous": [], "one_pass_probability": pytest.approx(0.95 * 0.99),
                                          "success_probability": pytest.approx(0.95 * 0.99),
                                          "total_cost": pytest.approx(12.0), "expected_cost": pytest.approx(ref_cost(task, []))}


def test_vap_selector_alg_2_1():
    task = vaplan.loads_task(CHAIN)
    res = vaplan.vap(task)
    assert vaplan.select_module(res, task, "b", 1) == "autonomous"
    assert vaplan.select_module(res, task, "a", 1) == "manual"
    assert vaplan.select_module(res, task, "a", 2) == "autonomous"
    assert vaplan.select_module(res, task, "S", 0) == "fixed"
    with pytest.raises(vaplan.PlanError):
        vaplan.select_module(res, task, "a", 4)


@pytest.mark.parametrize("edit,rule", [
    (("  c: {subtask: Z, autonomous:", "  c: {subtask: X, autonomous:"), "repeated"),
    (("manual: {cost: 3, next: [{to: G, p: 1}], failure_cost: 10}}", "manual: {cost: 3, next: [{to: G, p: 1}], failure_cost: 10}}\n  d: {goal: true}"), "off the path"),
    (("manual: {cost: 5, next: [{to: c, p: 0.99}]", "manual: {cost: 5, next: [{to: G, p: 0.99}]"), "same next node"),
    (("autonomous: {cost: 2, next: [{to: c, p: 0.9}]", "autonomous: {cost: 2, next: [{to: c, p: 0.5}, {to: c, p: 0.4}]"), "one group with one outcome"),
    (("  b: {subtask: Y, autonomous: {cost: 2, next: [{to: c, p: 0.9}], failure_cost: 10},\n", "  b: {subtask: Y,\n"), "both autonomous and manual"),
])
def test_vap_rejects_non_chains_saying_which_rule(edit, rule):
    text = CHAIN.replace(*edit)
    assert text != CHAIN
    task = vaplan.loads_task(text, warn=False)
    with pytest.raises(vaplan.NotAChainError, match=rule):
        vaplan.vap(task)


@SETTINGS
@given(task=tasks(max_nodes=10, max_subtasks=5, group_prob=0.3), data=st.data())
def test_branch_and_bound_warm_start_is_exact(task, data):
    """Any incumbent (names or a plan vector) still gives the exact optimum."""
    sw = list(task.switchable)
    bits = data.draw(st.lists(st.booleans(), min_size=len(sw), max_size=len(sw)))
    ref = reference_optimum(task)
    names = [s for s, on in zip(sw, bits, strict=True) if on]
    for inc in (names, np.array(bits, dtype=np.int8)):
        best = vaplan.optimum(task, method="branch_and_bound", incumbent=inc)
        assert best.expected_cost == pytest.approx(ref, rel=1e-9, abs=1e-9)
        assert ref_cost(task, best.autonomous) == pytest.approx(best.expected_cost, rel=1e-9, abs=1e-9)


def test_branch_and_bound_incumbent_errors():
    task = vaplan.parse_task(random_task_dict(5, n_nodes=12, n_subtasks=2, single_mode_prob=0.0, fixed_prob=0.0),
                             warn=False)
    with pytest.raises(vaplan.PlanError, match="not a switchable subtask"):
        vaplan.optimum(task, incumbent=["nope"])
    with pytest.raises(vaplan.PlanError, match="shape"):
        vaplan.optimum(task, incumbent=np.zeros(len(task.switchable) + 1, np.int8))


# -- Eq. 2.3-2.4: the probability that the ranking is wrong -----------------------------------------
@pytest.mark.parametrize("a", [0.5, 1.0, 3.0, 17.0])
def test_mislabel_probability_closed_form(a):
    """X ~ Beta(a, 1) has F(x) = x^a; against Y uniform, P(Y > X) = 1 - E[X] = 1 / (a + 1)."""
    from vaplan.planners import mislabel_probability

    assert mislabel_probability((a, 1.0), (1.0, 1.0)) == pytest.approx(1.0 / (a + 1.0), abs=2e-5)
    assert mislabel_probability((1.0, 1.0), (a, 1.0)) == pytest.approx(a / (a + 1.0), abs=2e-5)


@settings(max_examples=30, deadline=None)
@given(a=st.tuples(st.floats(0.5, 400), st.floats(0.5, 400)), b=st.tuples(st.floats(0.5, 400), st.floats(0.5, 400)))
def test_mislabel_probability_against_sampling(a, b):
    from vaplan.planners import mislabel_probability

    rng = np.random.default_rng(0)
    n = 400_000
    est = float((rng.beta(*b, n) > rng.beta(*a, n)).mean())
    sd = max(np.sqrt(est * (1 - est) / n), 1 / n)
    assert abs(mislabel_probability(a, b) - est) <= 5 * sd + 1e-4
    assert mislabel_probability(a, b) + mislabel_probability(b, a) == pytest.approx(1.0, abs=1e-5)


def test_vap_reports_eq_2_4_from_the_files_annotations():
    from vaplan.planners import mislabel_probability, success_posterior

    text = CHAIN.replace("autonomous: {cost: 1, next: [{to: b, p: 0.8}]", "autonomous: {cost: 1, n: 20, next: [{to: b, p: 0.8}]")
    text = text.replace("autonomous: {cost: 2, next: [{to: c, p: 0.9}]", "autonomous: {cost: 2, next: [{to: c, p: 0.9, p_ci: [0.75, 0.97]}]")
    task = vaplan.loads_task(text)
    res = vaplan.vap(task)
    assert res.ranking == ("Y", "X", "Z")
    x = success_posterior(task.nodes["a"].modes["autonomous"])
    y = success_posterior(task.nodes["b"].modes["autonomous"])
    assert x == pytest.approx((20 * 0.8 + 0.5, 20 * 0.2 + 0.5))
    sd = 0.22 / 3.92
    n_eff = 0.9 * 0.1 / sd**2 - 1
    assert y == pytest.approx((0.9 * n_eff, 0.1 * n_eff))
    assert res.mislabel[0] == pytest.approx(mislabel_probability(y, x))  # Y ranked above X
    assert 0.0 < res.mislabel[0] < 0.5
    assert res.mislabel[1] is None  # Z has no posterior: a point value
    assert res.to_dict()["mislabel"] == [{"higher": "Y", "lower": "X", "probability": res.mislabel[0]},
                                         {"higher": "X", "lower": "Z", "probability": None}]
    assert vaplan.vap(vaplan.loads_task(CHAIN)).mislabel == (None, None)
