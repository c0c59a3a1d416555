"""Several modes per subtask: modes plans, the generalised ladder and the optimum over the product of
the modes, against plainly written references (the nearest-degree rule, every plan evaluated by the
reference evaluator)."""

from __future__ import annotations

import dataclasses
import itertools
from types import MappingProxyType

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

import vaplan
from vaplan.engine import compile_task, ties
from vaplan.engine._modes import compile_modes
from vaplan.engine.reference import reference_values
from vaplan.model import DEFAULT_MODES, MANUAL, parse_task, task_to_dict
from vaplan.planners import levels, optimum
from vaplan.planners.modes import mode_ladder, mode_optimum
from vaplan.planners.vapplus import ladder
from vaplan.testing import modes_tasks, random_task_dict, tasks

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# -- the plain reference --------------------------------------------------------------------------
def plain_mode(task, node, want: str) -> str:
    """The nearest-degree rule read plainly: the wanted mode if offered, else the offered mode with the
    smallest |degree difference|, the first declared among equal distances."""
    if want in node.modes:
        return want
    names = list(task.modes)
    best = None
    for m in names:
        if m not in node.modes:
            continue
        d = abs(task.modes[m] - task.modes[want])
        if best is None or d < best[0]:
            best = (d, m)
    return best[1]


def plain_choices(task) -> dict[str, list[str]]:
    out: dict[str, set[str]] = {}
    for n in task.nodes.values():
        if n.kind == "assignable" and len(n.modes) >= 2:
            out.setdefault(n.subtask, set()).update(n.modes)
    return {s: [m for m in task.modes if m in out[s]] for s in task.subtasks if s in out}


def plain_value(task, plan: dict[str, str]) -> tuple[float, float]:
    """(E(start), P(start)) of a modes plan by the reference evaluator: every assignable node keeps
    only the mode the plan runs there (as its manual mode)."""
    low = min(task.modes, key=lambda m: task.modes[m])
    nodes = {}
    for nid, n in task.nodes.items():
        if n.kind == "assignable":
            m = plain_mode(task, n, plan.get(n.subtask, low))
            n = dataclasses.replace(n, modes=MappingProxyType({MANUAL: n.modes[m]}))
        nodes[nid] = n
    view = dataclasses.replace(task, nodes=MappingProxyType(nodes), modes=DEFAULT_MODES)
    E, P = reference_values(view, ())
    return E[task.start], P[task.start]


def plain_optimum(task) -> float:
    ch = plain_choices(task)
    subs = list(ch)
    return min(plain_value(task, dict(zip(subs, combo, strict=True)))[0]
               for combo in itertools.product(*(ch[s] for s in subs)))


def plain_ladder(task) -> list[tuple[dict[str, str], float]]:
    ch = plain_choices(task)
    deg = task.modes
    plan = {s: min(ms, key=lambda m: deg[m]) for s, ms in ch.items()}  # min: the first of the lowest
    out = [(dict(plan), plain_value(task, plan)[0])]
    while True:
        cands = [(s, m) for s in ch for m in ch[s] if deg[m] > deg[plan[s]]]
        if not cands:
            return out
        best, best_v = None, None
        for s, m in cands:
            v = plain_value(task, {**plan, s: m})[0]
            if best_v is None or (v < best_v and not ties(v, best_v)):
                best, best_v = (s, m), v
        plan[best[0]] = best[1]
        out.append((dict(plan), best_v))


def same(a: float, b: float) -> bool:
    return a == b or ties(a, b) or abs(a - b) <= 1e-9


# -- the nearest-degree rule ----------------------------------------------------------------------
GRADED = """
name: graded
modes: {manual: 0, assisted: 0.5, confirm: 0.5, autonomous: 1, autonomous_b: 1}
start: a
subtasks: {P1: pick, P2: place}
nodes:
  a: {subtask: P1, manual: {cost: 6, next: [{to: b, p: 1}]},
      confirm: {cost: 4, next: [{to: b, p: 1}]},
      autonomous_b: {cost: 2, next: [{to: b, p: 0.5}], failure_cost: 10}}
  b: {subtask: P2, manual: {cost: 4, next: [{to: g, p: 1}]}, assisted: {cost: 1, next: [{to: g, p: 1}]},
      autonomous: {cost: 0.5, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_a_node_runs_the_offered_mode_nearest_in_degree_ties_to_the_first_declared():
    task = vaplan.loads_task(GRADED)
    a, b = task.nodes["a"], task.nodes["b"]
    from vaplan.model import resolve

    assert resolve(task, a, "assisted") == "confirm"  # the same degree, not offered: confirm is at 0.5
    assert resolve(task, a, "autonomous") == "autonomous_b"
    assert resolve(task, b, "confirm") == "assisted"  # distance 0 to assisted
    assert resolve(task, b, "autonomous_b") == "autonomous"
    # a tie in distance: b offers 0, 0.5 and 1; a mode at 0.25 would be equally near 0 and 0.5
    t2 = vaplan.loads_task(GRADED.replace("confirm: 0.5", "confirm: 0.25"))
    assert resolve(t2, t2.nodes["b"], "confirm") == "manual"  # 0 and 0.5 both 0.25 away: manual declared first
    for node in (a, b):
        for m in task.modes:
            assert resolve(task, node, m) == plain_mode(task, node, m)


def test_a_modes_plan_costs_what_its_nodes_run_by_hand():
    task = vaplan.loads_task(GRADED)
    # P1 assisted -> a runs confirm (4); P2 autonomous_b -> b runs autonomous (0.5)
    res = vaplan.expected_cost(task, modes={"P1": "assisted", "P2": "autonomous_b"})
    assert res.expected_cost == 4.5 and res.success_probability == 1.0
    assert res.modes == {"P1": "assisted", "P2": "autonomous_b"}
    assert res.autonomous == ("P2",)  # the subtasks at degree 1
    assert vaplan.expected_cost(task, {"P1": "assisted", "P2": "autonomous_b"}).expected_cost == 4.5  # positional
    # P1 autonomous (a runs autonomous_b: 2 + 0.5 (b) + 0.5 * 10), P2 unnamed: its lowest mode (manual, 4)
    res = vaplan.expected_cost(task, modes={"P1": "autonomous"})
    assert res.expected_cost == 2 + 0.5 * 4 + 0.5 * 10
    assert res.modes == {"P1": "autonomous", "P2": "manual"}
    d = res.to_dict()
    assert d["modes"] == {"P1": "autonomous", "P2": "manual"} and d["autonomous"] == ["P1"]


def test_autonomous_means_the_first_highest_mode_for_the_listed_and_the_lowest_for_the_rest():
    task = vaplan.loads_task(GRADED)
    res = vaplan.expected_cost(task, ["P2"])
    assert res.expected_cost == 6 + 0.5
    assert res.modes == {"P1": "manual", "P2": "autonomous"}
    assert res.expected_cost == vaplan.expected_cost(task, modes={"P2": "autonomous"}).expected_cost


def test_a_plan_naming_an_undeclared_mode_or_subtask_is_refused_with_the_nearest():
    task = vaplan.loads_task(GRADED)
    with pytest.raises(vaplan.PlanError, match="did you mean 'assisted'"):
        vaplan.expected_cost(task, modes={"P1": "asisted"})
    with pytest.raises(vaplan.PlanError, match="unknown subtask 'P3'"):
        vaplan.expected_cost(task, modes={"P3": "manual"})


# -- two-mode files: exactly today's numbers --------------------------------------------------------
@SETTINGS
@given(tasks(group_prob=0.4, loop_prob=0.3))
def test_the_generalised_ladder_is_alg_3_1_on_two_mode_files(task):
    got = mode_ladder(task)
    want = ladder(compile_task(task))
    assert [lv.switched for lv in got] == [lv.switched for lv in want]
    assert [lv.autonomous for lv in got] == [lv.autonomous for lv in want]
    assert [lv.expected_cost for lv in got] == [lv.expected_cost for lv in want]  # the same bits
    assert [lv.success_probability for lv in got] == [lv.success_probability for lv in want]


@SETTINGS
@given(tasks(group_prob=0.4, loop_prob=0.3))
def test_an_unused_third_mode_changes_no_number(task):
    """The same file declaring ``assisted`` that no node offers: it goes through the modes planners
    and keeps every number of the two-mode ones."""
    doc = task_to_dict(task)
    doc["modes"] = {"manual": 0, "assisted": 0.5, "autonomous": 1}
    multi = parse_task(doc, warn=False)
    assert multi.multimode and multi.switchable == task.switchable
    a, b = levels(task), levels(multi)
    assert [lv.expected_cost for lv in a.levels] == [lv.expected_cost for lv in b.levels]
    assert [lv.autonomous for lv in a.levels] == [lv.autonomous for lv in b.levels]
    assert [lv.modes for lv in a.levels] == [lv.modes for lv in b.levels]
    for auto in (list(task.switchable), list(task.switchable[:1]), []):
        x, y = vaplan.expected_cost(task, auto), vaplan.expected_cost(multi, auto)
        assert x.expected_cost == y.expected_cost and x.success_probability == y.success_probability
        assert x.modes == y.modes
        z = vaplan.expected_cost(multi, modes=dict(x.modes))
        assert same(z.expected_cost, x.expected_cost)
    if len(task.switchable) <= 6:
        assert same(optimum(task).expected_cost, optimum(multi).expected_cost)


# -- several modes: the reference ------------------------------------------------------------------
@SETTINGS
@given(modes_tasks(group_prob=0.3))
def test_every_modes_plan_costs_what_the_reference_says(task):
    ch = plain_choices(task)
    subs = list(ch)
    for combo in itertools.islice(itertools.product(*(ch[s] for s in subs)), 40):
        plan = dict(zip(subs, combo, strict=True))
        res = vaplan.expected_cost(task, modes=plan)
        e, p = plain_value(task, plan)
        assert same(res.expected_cost, e)
        assert abs(res.success_probability - p) <= 1e-9


@SETTINGS
@given(modes_tasks(group_prob=0.3, loop_prob=0.25))
def test_every_modes_plan_costs_what_the_reference_says_with_loops(task):
    ch = plain_choices(task)
    subs = list(ch)
    for combo in itertools.islice(itertools.product(*(ch[s] for s in subs)), 20):
        plan = dict(zip(subs, combo, strict=True))
        assert same(vaplan.expected_cost(task, modes=plan).expected_cost, plain_value(task, plan)[0])


@SETTINGS
@given(modes_tasks(group_prob=0.3))
def test_the_generalised_ladder_is_the_plain_greedy_one(task):
    got = mode_ladder(task)
    want = plain_ladder(task)
    assert len(got) == len(want)
    for lv, (plan, e) in zip(got, want, strict=True):
        assert lv.modes == plan
        assert same(lv.expected_cost, e)


@SETTINGS
@given(modes_tasks(group_prob=0.3, loop_prob=0.25))
def test_the_generalised_ladder_is_the_plain_greedy_one_with_loops(task):
    got = mode_ladder(task)
    want = plain_ladder(task)
    assert [lv.modes for lv in got] == [plan for plan, _ in want]


@SETTINGS
@given(modes_tasks(group_prob=0.3))
def test_the_optimum_over_the_modes_is_the_exhaustive_reference(task):
    ref = plain_optimum(task)
    for method in ("exhaustive", "branch_and_bound"):
        got = mode_optimum(task, method)
        assert same(got["expected_cost"], ref), method
        assert same(plain_value(task, got["modes"])[0], ref)
    best = optimum(task)
    assert same(best.expected_cost, ref) and set(best.modes) == set(plain_choices(task))
    res = levels(task, with_optimum=True)
    assert res.greedy_gap is not None and res.greedy_gap >= -1e-9


@SETTINGS
@given(modes_tasks(group_prob=0.3, loop_prob=0.25))
def test_the_optimum_over_the_modes_with_loops(task):
    got = mode_optimum(task)
    assert got["method"] == "exhaustive"
    assert same(got["expected_cost"], plain_optimum(task))


def test_branch_and_bound_refuses_loops_and_unknown_methods():
    doc = random_task_dict(3, n_nodes=6, loop_prob=0.9)
    doc["modes"] = {"manual": 0, "assisted": 0.5, "autonomous": 1}
    task = parse_task(doc, warn=False)
    assert task.cyclic
    with pytest.raises(vaplan.PlanError, match="without loops"):
        mode_optimum(task, "branch_and_bound")
    with pytest.raises(vaplan.PlanError, match="unknown optimum method"):
        mode_optimum(task, "bellman")


def test_the_ladder_of_the_graded_example_by_hand():
    task = vaplan.loads_task(GRADED)
    lv = levels(task, with_optimum=True)
    # level 0: a manual (6) + b manual (4); P1's choices: manual, confirm, autonomous_b; P2's: manual,
    # assisted, autonomous
    assert [x.expected_cost for x in lv.levels][:1] == [10.0]
    # candidates from level 0: P1 confirm 8, P1 autonomous_b 2 + 0.5*4 + 5 = 9, P2 assisted 7, P2 autonomous 6.5
    assert (lv.levels[1].switched, lv.levels[1].mode, lv.levels[1].expected_cost) == ("P2", "autonomous", 6.5)
    # then P1 confirm 4.5 or autonomous_b 2 + 0.25 + 5 = 7.25: confirm
    assert (lv.levels[2].switched, lv.levels[2].mode, lv.levels[2].expected_cost) == ("P1", "confirm", 4.5)
    assert (lv.levels[3].switched, lv.levels[3].mode, lv.levels[3].expected_cost) == ("P1", "autonomous_b", 7.25)
    assert len(lv.levels) == 4 and lv.optimal_level == 2
    assert lv.global_optimum.expected_cost == 4.5 and lv.greedy_gap == 0.0
    assert lv.to_dict()["levels"][2]["modes"] == {"P1": "confirm", "P2": "autonomous"}
    assert np.isfinite(lv.costs).all()


# -- the kept candidate columns: the bits of a full evaluation per candidate -----------------------
def engine_greedy(task) -> list[tuple[dict[str, str], float, float]]:
    """The generalised ladder read plainly on the engine: every candidate pair's plan evaluated in
    full (:meth:`ModesCompiled.evaluate`) at every level, the engine's tie rule."""
    mc = compile_modes(task)
    deg = mc.degree
    cur = np.array([min(np.flatnonzero(mc.offers[s]), key=lambda j: (deg[j], j)) for s in range(mc.k)], np.int64)
    out = [(mc.plan_of(cur), *mc.evaluate(cur))]
    while True:
        best, best_v = None, None
        for s in range(mc.k):
            for j in np.flatnonzero(mc.offers[s]):
                if deg[j] > deg[cur[s]]:
                    alt = cur.copy()
                    alt[s] = j
                    v = mc.evaluate(alt, success=False)[0]
                    if best_v is None or (v < best_v and not ties(v, best_v)):
                        best, best_v = (s, j), v
        if best is None:
            return out
        cur[best[0]] = best[1]
        out.append((mc.plan_of(cur), *mc.evaluate(cur)))


def _bits_match(task) -> None:
    got = mode_ladder(task)
    want = engine_greedy(task)
    assert [lv.modes for lv in got] == [plan for plan, _, _ in want]
    assert [lv.expected_cost for lv in got] == [e for _, e, _ in want]  # the same bits
    assert [lv.success_probability for lv in got] == [p for _, _, p in want]


#: BLOCK_FRACTION values forcing each scorer: 0 = blocks of columns scored afresh every level,
#: 2 = every candidate's column kept across levels.
SCORERS = pytest.mark.parametrize("fraction", [0.0, 2.0], ids=["blocks", "kept-columns"])


@SCORERS
@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(task=modes_tasks(group_prob=0.3, max_nodes=12, max_subtasks=4))
def test_the_pair_scorers_score_every_pair_with_the_bits_of_a_full_evaluation(task, fraction, monkeypatch):
    monkeypatch.setattr("vaplan.planners.modes.BLOCK_FRACTION", fraction)  # the same for every example
    _bits_match(task)


@SCORERS
@pytest.mark.parametrize("seed", [3, 11])
def test_the_pair_scorers_on_a_compiled_size_task(seed, fraction, monkeypatch):
    """A task big enough for the kernels to run compiled: the same bits as full evaluations, and as
    the same kernels run as plain Python."""
    from vaplan.engine import kernel_mode

    monkeypatch.setattr("vaplan.planners.modes.BLOCK_FRACTION", fraction)
    task = parse_task(random_modes_dict_big(seed), warn=False)
    _bits_match(task)
    with kernel_mode("python"):
        slow = mode_ladder(task)
    with kernel_mode("compiled"):
        fast = mode_ladder(task)
    assert [(lv.modes, lv.expected_cost, lv.success_probability) for lv in slow] == \
        [(lv.modes, lv.expected_cost, lv.success_probability) for lv in fast]


def random_modes_dict_big(seed: int) -> dict:
    from vaplan.testing import random_modes_dict

    return random_modes_dict(seed, n_nodes=160, n_subtasks=6, group_prob=0.3, max_out=5)


@SETTINGS
@given(modes_tasks(group_prob=0.3, max_nodes=10))
def test_the_naive_ladder_over_modes_is_the_incremental_one(task):
    a, b = mode_ladder(task), mode_ladder(task, method="naive")
    assert [(lv.modes, lv.expected_cost, lv.success_probability) for lv in a] == \
        [(lv.modes, lv.expected_cost, lv.success_probability) for lv in b]
