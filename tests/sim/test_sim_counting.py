"""The two counting rules of the experiments' module tables (Tables 5.1/6.2) on a hand-made trial
log whose tables are computed by hand here, and the thesis' counting against a plain reference on
random logs; the first-pass measure and the learning analysis' stable round."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import require_module

require_module("pyarrow")
require_module("scipy")

import vaplan  # noqa: E402
from vaplan.data import fit  # noqa: E402
from vaplan.sim.phases import MODULE_KEYS, first_pass, fit_modules, one_pass, plan_summary  # noqa: E402
from vaplan.sim.picking.pick_experiment import stable_from  # noqa: E402

# S (fixed) -> a (subtask A) -> b_auto after an autonomous a, b_man after a manual one (both subtask
# B, as the disinfection cell splits P5-P7 by P4's mode); every failure restarts at S.
TASK = """
format: vaplan/1
name: restart chain
start: S
subtasks: {A: first, B: second}
nodes:
  S: {fixed: {cost: 0, next: [{to: a, p: 1}]}}
  a:
    subtask: A
    autonomous: {cost: 2, next: [{to: b_auto, p: 0.9}], failure_to: S}
    manual: {cost: 4, next: [{to: b_man, p: 0.8}], failure_to: S}
  b_auto:
    subtask: B
    autonomous: {cost: 3, next: [{to: G, p: 0.9}], failure_to: S}
    manual: {cost: 5, next: [{to: G, p: 0.8}], failure_to: S}
  b_man:
    subtask: B
    autonomous: {cost: 3, next: [{to: G, p: 0.9}], failure_to: S}
    manual: {cost: 5, next: [{to: G, p: 0.8}], failure_to: S}
  G: {goal: true}
"""


def _log():
    """Four trials; (node, mode, result, seconds, next); S rows take no time."""
    trials = {
        # a manual re-try then success, b_man manual fault; restart: all autonomous, picked
        "t1": [("S", "fixed", "success", 0, "a"), ("a", "manual", "retry", 3, ""), ("a", "manual", "success", 5, "b_man"),
               ("b_man", "manual", "fault", 4, ""),
               ("S", "fixed", "success", 0, "a"), ("a", "autonomous", "success", 2, "b_auto"),
               ("b_auto", "autonomous", "success", 3, "G")],
        # b_auto autonomous fault; restart, a autonomous fault; restart, a manual, b_man re-try then success
        "t2": [("S", "fixed", "success", 0, "a"), ("a", "autonomous", "success", 2, "b_auto"),
               ("b_auto", "autonomous", "fault", 3, ""),
               ("S", "fixed", "success", 0, "a"), ("a", "autonomous", "fault", 1, ""),
               ("S", "fixed", "success", 0, "a"), ("a", "manual", "success", 4, "b_man"),
               ("b_man", "manual", "retry", 1, ""), ("b_man", "manual", "success", 5, "G")],
        "t3": [("S", "fixed", "success", 0, "a"), ("a", "autonomous", "success", 2, "b_auto"),
               ("b_auto", "manual", "success", 6, "G")],
        # b_man autonomous fault; restart, all manual
        "t4": [("S", "fixed", "success", 0, "a"), ("a", "manual", "success", 4, "b_man"),
               ("b_man", "autonomous", "fault", 1, ""),
               ("S", "fixed", "success", 0, "a"), ("a", "manual", "success", 3, "b_man"),
               ("b_man", "manual", "success", 5, "G")],
    }
    rows = []
    for tid, steps in trials.items():
        t = 0.0
        for node, mode, result, dt, nxt in steps:
            rows.append({"trial_id": tid, "node": node, "mode": mode, "result": result, "start": t, "end": t + dt,
                         "next_node": nxt, "subtask": {"a": "A", "S": ""}.get(node, "B")})
            t += dt
    return _events(rows)


def _events(rows):
    import pyarrow as pa

    from vaplan.data.schema import arrow_schema

    base = dict(operator="op1", condition="", trial_index=1, subtask="", next_node="", level=None, plan="", features=None)
    return pa.Table.from_pylist([{**base, **r} for r in rows], schema=arrow_schema())


# Table 5.1 of the log, by hand.
#
# local: a fault fails its own execution; a re-try is folded into the attempt after it (its time added).
#   A auto   : t1 ok 2, t2 ok 2, t2 fault 1, t3 ok 2                 -> n 4, p 3/4, time 7/4
#   A manual : t1 ok 3+5, t2 ok 4, t4 ok 4, t4 ok 3                  -> n 4, p 1,   time 19/4
#   B auto   : b_auto t1 ok 3, t2 fault 3 (n 2, p 1/2); b_man t4 fault 1 (n 1, p 0)
#                                                   pooled n-weighted -> n 3, p 1/3, time 7/3
#   B manual : b_auto t3 ok 6 (n 1, p 1); b_man t1 fault 4, t2 ok 1+5, t4 ok 5 (n 3, p 2/3, time 5)
#                                                                     -> n 4, p 3/4, time 21/4
# thesis: every row an attempt, a re-try a failure, a fault fails every module before it in its trial.
#   t1's fault (b_man) charges a's re-try and a's success; t2's last fault (a auto) charges the first
#   a auto and b_auto; t4's fault charges the first a manual. S is a fixed step, never charged.
#   A auto   : t1 ok 2, t2 F 2, t2 F 1, t3 ok 2                      -> n 4, p 2/4, time 7/4
#   A manual : t1 F 3, t1 F 5, t2 ok 4, t4 F 4, t4 ok 3              -> n 5, p 2/5, time 19/5
#   B auto   : as local (no module before a fault succeeded there)   -> n 3, p 1/3, time 7/3
#   B manual : b_auto t3 ok 6 (n 1, p 1); b_man t1 F 4, t2 F 1, t2 ok 5, t4 ok 5 (n 4, p 1/2, time 15/4)
#                                                                     -> n 5, p 3/5, time 21/5
BY_HAND = {
    "local": {"autonomous_success": {"A": 3 / 4, "B": 1 / 3}, "autonomous_time": {"A": 7 / 4, "B": 7 / 3},
              "manual_success": {"A": 1.0, "B": 3 / 4}, "manual_time": {"A": 19 / 4, "B": 21 / 4},
              "module_n": {"A/autonomous": 4, "A/manual": 4, "B/autonomous": 3, "B/manual": 4}},
    "thesis": {"autonomous_success": {"A": 2 / 4, "B": 1 / 3}, "autonomous_time": {"A": 7 / 4, "B": 7 / 3},
               "manual_success": {"A": 2 / 5, "B": 3 / 5}, "manual_time": {"A": 19 / 5, "B": 21 / 5},
               "module_n": {"A/autonomous": 4, "A/manual": 5, "B/autonomous": 3, "B/manual": 5}},
}


@pytest.mark.parametrize("attribution", ["local", "thesis"])
def test_table_5_1_of_a_hand_made_log(attribution):
    task = vaplan.loads_task(TASK)
    _fitted, _pooled, table = fit_modules(task, _log(), attribution=attribution)
    want = BY_HAND[attribution]
    assert set(table) == set(MODULE_KEYS)
    assert table["module_n"] == want["module_n"]
    for key in ("autonomous_success", "autonomous_time", "manual_success", "manual_time"):
        assert set(table[key]) == {"A", "B"}
        for s in ("A", "B"):
            # fitted p are rounded down to 6 decimals and a never-seen outcome gets 1e-6
            assert table[key][s] == pytest.approx(want[key][s], abs=2e-6), (key, s)


def test_the_thesis_counting_charges_the_modules_of_every_pass_before_a_fault():
    """t2 faults twice: its second pass' a autonomous fault charges nothing new, but a module of
    the second pass before the second fault must be charged (the first fault alone would not)."""
    task = vaplan.loads_task(TASK)
    rows = [("a", "autonomous", "fault", 1, ""), ("a", "manual", "success", 4, "b_man"),
            ("b_man", "manual", "fault", 2, ""), ("a", "manual", "success", 4, "b_man"),
            ("b_man", "manual", "success", 3, "G")]
    t = 0.0
    ev = []
    for node, mode, result, dt, nxt in rows:
        ev.append({"trial_id": "x", "node": node, "mode": mode, "result": result, "start": t, "end": t + dt,
                   "next_node": nxt})
        t += dt
    res = fit(task, _events(ev), attribution="thesis", warn=False)
    am = next(m for m in res.modes if m.path == "nodes.a.manual")
    assert am.n == 2 and am.groups[0][0].k == 1  # the first pass' a manual is charged by b_man's fault


# -- the thesis' counting against a plain reference on random logs --------------------------------

STEP = st.tuples(st.sampled_from(["a", "b_auto", "b_man"]), st.sampled_from(["autonomous", "manual"]),
                 st.sampled_from(["success", "success", "retry", "fault"]), st.integers(1, 5))


def _reference(trials: list[list[tuple]]) -> dict[tuple[str, str], tuple[int, int, float]]:
    """Per (node, mode): attempts, successes, summed seconds, counted the thesis' way in plain loops."""
    out: dict[tuple[str, str], list] = {}
    for steps in trials:
        faults = [i for i, s in enumerate(steps) if s[2] == "fault"]
        last = faults[-1] if faults else -1
        for i, (node, mode, result, dt) in enumerate(steps):
            acc = out.setdefault((node, mode), [0, 0, 0.0])
            acc[0] += 1
            acc[1] += result == "success" and i > last
            acc[2] += dt
    return {k: tuple(v) for k, v in out.items()}


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(STEP, min_size=1, max_size=8), min_size=1, max_size=6))
def test_thesis_counting_matches_a_plain_reference(trials):
    task = vaplan.loads_task(TASK)
    ev = []
    for ti, steps in enumerate(trials):
        t = 0.0
        for node, mode, result, dt in steps:
            nxt = {"a": "b_auto" if mode == "autonomous" else "b_man"}.get(node, "G") if result == "success" else ""
            ev.append({"trial_id": f"t{ti}", "node": node, "mode": mode, "result": result, "start": t,
                       "end": t + dt, "next_node": nxt})
            t += dt
    res = fit(task, _events(ev), attribution="thesis", warn=False)
    ref = _reference(trials)
    for m in res.modes:
        if m.node in ("S",):
            continue
        n, k, secs = ref.get((m.node, m.mode), (0, 0, 0.0))
        assert m.n == n, m.path
        if n:
            assert sum(o.k for o in m.groups[0]) == k, m.path
            assert m.cost == pytest.approx(secs / n), m.path


# -- the first pass and the learning analysis ------------------------------------------------------

def test_first_pass_ends_at_the_first_fault_or_goal_and_one_pass_predicts_it():
    task = vaplan.loads_task(TASK)
    t, ok = first_pass(_trial("t1"), {"G"})
    assert (t, ok) == (12.0, False)  # a re-try 3 + a 5 + b_man's fault 4
    assert first_pass(_trial("t3"), {"G"}) == (8.0, True)
    # one pass of the all-manual plan: 4 + 0.8 * 5 seconds, picks with 0.8 * 0.8
    r = vaplan.expected_cost(one_pass(task), ())
    assert r.expected_cost == pytest.approx(4 + 0.8 * 5) and r.success_probability == pytest.approx(0.64)
    assert vaplan.expected_cost(task, ()).expected_cost > r.expected_cost  # finishing includes restarts


def _trial(tid: str) -> list[dict]:
    return [r for r in _log().to_pylist() if r["trial_id"] == tid]


@pytest.mark.parametrize("choices, want", [
    ([["P1"]], 1),
    ([["P1"], ["P2"], ["P2"]], 2),
    ([["P1", "P2"], ["P2", "P1"]], 1),
    ([["P1"], ["P1"], ["P2"]], 3),
    ([], None),
])
def test_stable_from(choices, want):
    assert stable_from(choices) == want


def test_a_fit_no_plan_can_price_says_so():
    """A module charged with nearly every fault leaves a restart loop no trial leaves in double
    precision: the plan summary has no plan and the planner's reason."""
    task = vaplan.loads_task(TASK)
    hopeless = task.with_values({f"nodes.{n}.{m}.next[0].p": 1e-18 for n in ("a", "b_auto", "b_man")
                                 for m in ("autonomous", "manual")})
    got = plan_summary(hopeless)
    assert got["ladder"] is None and got["optimal_level"] is None and "singular" in got["plan_error"]
    fine = plan_summary(task)
    assert "plan_error" not in fine and len(fine["ladder"]) == 3
    assert fine["optimum"]["expected_cost"] == pytest.approx(vaplan.optimum(task).expected_cost)


def test_learning_rounds_are_fitted_under_both_counting_rules():
    """Rounds of the hand-made log (t1, t2 in round 1; t3, t4 in round 2): round 1's manual A under
    each rule by hand, and the cumulative round 2 is the whole log's Table 5.1 under each rule."""
    import pyarrow as pa

    from vaplan.sim.picking.pick_experiment import learning

    task = vaplan.loads_task(TASK)
    log = _log()
    idx = [1 if t in ("t1", "t2") else 2 for t in log.column("trial_id").to_pylist()]
    log = log.set_column(log.schema.get_field_index("trial_index"), "trial_index", pa.array(idx, pa.int64()))
    got = learning(task, log, 2)
    assert [e["round"] for e in got] == [1, 2] and [e["trials"] for e in got] == [2, 2]
    one = got[0]
    # round 1, manual A: local t1 ok (3 + 5), t2 ok 4; thesis t1 F 3, t1 F 5 (b_man's fault after them), t2 ok 4
    assert one["this_round"]["module_n"]["A/manual"] == 2
    assert one["this_round"]["manual_success"]["A"] == pytest.approx(1.0, abs=2e-6)
    assert one["thesis_counting"]["this_round"]["module_n"]["A/manual"] == 3
    assert one["thesis_counting"]["this_round"]["manual_success"]["A"] == pytest.approx(1 / 3, abs=2e-6)
    for rule, fit_of in (("local", lambda e: e["cumulative"]), ("thesis", lambda e: e["thesis_counting"]["cumulative"])):
        for key, want in BY_HAND[rule].items():
            have = fit_of(got[1])[key]
            assert have == pytest.approx(want, abs=2e-6), (rule, key)
        assert fit_of(got[1])["choice"] is not None and len(fit_of(got[1])["predicted"]) == 3
