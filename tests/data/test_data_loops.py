"""Trial data on task graphs with loops: synthetic trials follow failure transitions, ``fit`` learns
where the process went after each failure (and what the recovery cost), ``compare`` charges every
failure the trial paid for."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

import vaplan
from vaplan.data import compare, fit, synth
from vaplan.data.compare import trial_costs
from vaplan.data.schema import arrow_schema

RESTART = """
name: restart chain
units: s
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 1, failure_to: a},
      manual: {cost: 5, next: [{to: b, p: 0.95}], failure_cost: 3, failure_to: a}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.7}], failure_cost: 4, failure_to: a},
      manual: {cost: 6, next: [{to: c, p: 0.9}], failure_cost: 2, failure_to: b}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.6, cost: 0.5}, {to: b, p: 0.3}], failure_cost: 30},
      manual: {cost: 4, next: [{to: g, p: 0.99}], failure_cost: 30}}
  g: {goal: true}
"""


@pytest.fixture(scope="module")
def task():
    return vaplan.loads_task(RESTART, source="restart.yaml")


def skeleton_without_failure_to(task):
    """The same structure with every failure terminal (what a first model of the task says)."""
    return vaplan.loads_task(RESTART.replace(", failure_to: a", "").replace(", failure_to: b", ""), source="sk.yaml")


def test_synthetic_trials_follow_failure_transitions(task):
    ev = synth(task, trials=300, seed=4, plan=["P1", "P2", "P3"], cv=0.2).to_pylist()
    by_trial: dict[str, list[dict]] = {}
    for e in ev:
        by_trial.setdefault(e["trial_id"], []).append(e)
    followed = 0
    for rows in by_trial.values():
        for r, nxt in zip(rows, rows[1:], strict=False):
            if r["result"] == "fault":
                want = task.nodes[r["node"]].modes[r["mode"]].groups[0].failure_to
                assert want is not None and nxt["node"] == want
                assert nxt["start"] == pytest.approx(r["end"] + task.nodes[r["node"]].modes[r["mode"]].groups[0].failure_cost)
                followed += 1
        last = rows[-1]
        assert last["result"] == "fault" and last["node"] == "c" or last["next_node"] == "g"
    assert followed > 50


def test_compare_on_loops_measures_the_time_to_finish(task):
    ev = synth(task, trials=3000, seed=11, levels="all", cv=0.3)
    res = compare(task, ev)
    assert [lv.level for lv in res.levels] == [0, 1, 2, 3]
    for lv in res.levels:
        assert abs(lv.measured - lv.predicted) <= 4.5 * lv.stderr, lv
        assert lv.success_probability == pytest.approx(vaplan.expected_cost(
            task, vaplan.levels(task).levels[lv.level].autonomous).success_probability)
        assert abs(lv.measured_success - lv.success_probability) <= 4.5 * np.sqrt(
            max(lv.success_probability * (1 - lv.success_probability), 1e-3) / lv.n)
    # a trial's cost charges the failure cost of each failure transition it followed
    costs = trial_costs(task, ev)
    rows = [e for e in ev.to_pylist() if e["trial_id"] == next(iter(costs))]
    want = sum(r["end"] - r["start"] for r in rows)
    for r in rows:
        g = task.nodes[r["node"]].modes[r["mode"]].groups[0]
        want += next((o.cost for o in g.outcomes if o.to == r["next_node"]), 0.0) if r["result"] == "success" \
            else g.failure_cost
    assert costs[rows[0]["trial_id"]][0] == pytest.approx(want)


def test_fit_learns_failure_destinations_and_recovery_costs(task):
    ev = synth(task, trials=2500, seed=7, cv=0.3, recovery=True)
    res = fit(skeleton_without_failure_to(task), ev, warn=False)
    ft = res.task
    for nid in ("a", "b", "c"):
        for mode in ("autonomous", "manual"):
            g_true = task.nodes[nid].modes[mode].groups[0]
            g = ft.nodes[nid].modes[mode].groups[0]
            assert g.failure_to == g_true.failure_to, (nid, mode)
            if g_true.failure_to is None:  # terminal, as the skeleton says: nothing to add
                assert "x-failure-destinations" not in ft.nodes[nid].modes[mode].annotations
                continue
            dests = ft.nodes[nid].modes[mode].annotations["x-failure-destinations"]  # a next: mode holds them
            key = g_true.failure_to
            assert set(dests) == {key} and dests[key]["p"] == 1.0
            n_fail = dests[key]["n"]
            assert n_fail >= 5
            # every failure went there: the interval of Beta(1 + n, 1), whose quantile q is q ** (1 / (n + 1))
            assert dests[key]["p_ci"] == pytest.approx([0.025 ** (1 / (n_fail + 1)), 0.975 ** (1 / (n_fail + 1))],
                                                       abs=2e-6)
            lo, hi = g.annotations["failure_cost_ci"]  # measured from the recovery rows
            assert lo - 0.15 * g_true.failure_cost <= g_true.failure_cost <= hi + 0.15 * g_true.failure_cost
    m = next(m for m in res.modes if m.path == "nodes.b.autonomous")
    assert m.failure_to == "a" and set(m.failure_destinations) == {"a"}
    assert res.to_dict()["modes"][0]["failure_destinations"]
    # the fitted file has the loops, and its E is close to the true one
    e_true = vaplan.expected_cost(task, ["P1", "P2"]).expected_cost
    e_fit = vaplan.expected_cost(ft, ["P1", "P2"]).expected_cost
    assert e_fit == pytest.approx(e_true, rel=0.1)


def _events(rows):
    cols = {c: [] for c in arrow_schema().names}
    for r in rows:
        full = {"operator": "", "condition": "", "trial_index": 1, "subtask": "", "next_node": "", "level": None,
                "plan": "", "features": None, **r}
        for c in cols:
            cols[c].append(full[c])
    return pa.table({c: pa.array(v, arrow_schema().field(c).type) for c, v in cols.items()}, schema=arrow_schema())


def destination_trials(n, share, seed):
    """Trials in which b faults and then either goes back to a (with prob. ``share``) or ends."""
    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n):
        t, tid = 0.0, f"t{k}"
        rows.append({"trial_id": tid, "node": "a", "subtask": "P1", "mode": "autonomous", "start": t, "end": t + 2,
                     "result": "success", "next_node": "b"})
        t += 2
        rows.append({"trial_id": tid, "node": "b", "subtask": "P2", "mode": "autonomous", "start": t, "end": t + 3,
                     "result": "fault"})
        t += 3
        if rng.random() < share:
            rows.append({"trial_id": tid, "node": "a", "subtask": "P1", "mode": "autonomous", "start": t + 1,
                         "end": t + 3, "result": "success", "next_node": "b"})
            rows.append({"trial_id": tid, "node": "b", "subtask": "P2", "mode": "autonomous", "start": t + 3,
                         "end": t + 6, "result": "success", "next_node": "c"})
    return _events(rows)


def test_several_destinations_keep_the_most_frequent_with_a_note(task):
    res = fit(skeleton_without_failure_to(task), destination_trials(200, 0.7, 0), warn=False)
    md = res.task.nodes["b"].modes["autonomous"]
    assert md.groups[0].failure_to == "a"
    dests = md.annotations["x-failure-destinations"]
    assert set(dests) == {"a", "(abort)"}
    assert dests["a"]["n"] + dests["(abort)"]["n"] == 200
    assert "several places" in md.annotations["note"] and "failure_to is the most frequent, a" in md.annotations["note"]
    # mostly terminal: failure_to stays unset
    res = fit(task, destination_trials(200, 0.2, 1), warn=False)
    assert res.task.nodes["b"].modes["autonomous"].groups[0].failure_to is None


def test_destination_intervals_cover_the_true_share():
    task = vaplan.loads_task(RESTART)
    sk = skeleton_without_failure_to(task)
    hits = 0
    seeds = range(40)
    for s in seeds:
        res = fit(sk, destination_trials(60, 0.7, 100 + s), warn=False, n_boot=50)
        lo, hi = res.task.nodes["b"].modes["autonomous"].annotations["x-failure-destinations"]["a"]["p_ci"]
        hits += lo <= 0.7 <= hi
    assert hits >= 0.85 * len(seeds)
