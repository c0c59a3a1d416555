"""OnlinePlanner on task graphs with loops and with failures that go forward (``failure_to``)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.analysis import OnlinePlanner
from vaplan.engine import ties
from vaplan.testing import random_task_dict


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), loops=st.booleans())
def test_online_follows_updates_on_loops(seed, loops):
    doc = random_task_dict(seed, n_nodes=8, n_subtasks=3, group_prob=0.2, loop_prob=0.4 if loops else 0.0)
    if not loops:  # failures that go forward: an acyclic graph with failure_to
        ids = list(doc["nodes"])
        for i, nid in enumerate(ids[:-1]):
            for m in doc["nodes"][nid].values():
                if isinstance(m, dict) and "next" in m:
                    m["failure_to"] = ids[-1 if i % 2 else i + 1]
    task = vaplan.parse_task(doc, warn=False)
    planner = OnlinePlanner(task)
    rng = np.random.default_rng(seed)
    paths = [p for p, _ in task.parameters()]
    for _ in range(3):
        path = paths[int(rng.integers(len(paths)))]
        old = planner.get(path)
        new = min(1.0, old * 0.5 + 1e-3) if path.endswith(".p") else old * 1.5 + 1
        try:
            planner.update({path: new})
        except vaplan.PlanError:
            continue
        expected = planner.task
        if planner._restart is None:  # recomputed by the planners: bit for bit
            assert planner.levels() == vaplan.levels(expected)
        else:  # kept on the graph cut at the start: up to rounding
            assert_same_ladder(planner.levels(), vaplan.levels(expected))
        got, fresh = planner.optimum(), vaplan.optimum(expected)
        assert ties(got.expected_cost, fresh.expected_cost)


def _with_restarts(task, seed: int, restart: float, retry: float):
    """``task`` with some groups' failures restarting at the start or retrying in place."""
    from vaplan.model import task_to_dict

    doc = task_to_dict(task)
    rng = np.random.default_rng(seed)
    for nid, node in doc["nodes"].items():
        for m in node.values():
            if isinstance(m, dict) and "next" in m:
                u = rng.random()
                if u < restart:
                    m["failure_to"] = doc["start"]
                elif u < restart + retry:
                    m["failure_to"] = nid
    return vaplan.parse_task(doc, warn=False)


def assert_same_ladder(got, want, rel=1e-12):
    """The same greedy order and levels; costs and success probabilities equal up to rounding."""
    assert [(lv.level, lv.switched, lv.autonomous) for lv in got.levels] == \
        [(lv.level, lv.switched, lv.autonomous) for lv in want.levels]
    for g, w in zip(got.levels, want.levels, strict=True):
        assert g.expected_cost == w.expected_cost or abs(g.expected_cost - w.expected_cost) <= rel * abs(
            w.expected_cost), (g, w)
        assert abs(g.success_probability - w.success_probability) <= rel * abs(w.success_probability) + 1e-15, (g, w)
    assert (got.task, got.units, got.subtasks, got.fixed) == (want.task, want.units, want.subtasks, want.fixed)
    assert (got.optimal_level, got.convex) == (want.optimal_level, want.convex)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(3, 30), k=st.integers(1, 6),
       restart=st.sampled_from([0.05, 0.3, 0.8]), retry=st.sampled_from([0.0, 0.3]),
       steps=st.lists(st.tuples(st.integers(0, 10_000), st.floats(0.05, 1.8), st.integers(1, 3)),
                      min_size=1, max_size=8))
def test_online_restarts_follow_updates(seed, n, k, restart, retry, steps):
    """Restarts to the start and retries in place: the ladder kept on the cut graph equals a fresh
    vaplan.levels after every update (and the optimum, recomputed, a fresh vaplan.optimum)."""
    from vaplan.testing import random_chain_task

    task = _with_restarts(random_chain_task(n, min(k, n), seed=seed, one_node_per_subtask=True), seed, restart, retry)
    planner = OnlinePlanner(task)
    assert planner._restart is not None or not task.cyclic  # the incremental path, not the fallback
    assert_same_ladder(planner.levels(), vaplan.levels(task))
    paths = [p for p, _ in task.parameters()]
    for pick, factor, batch in steps:
        chosen = [paths[(pick + 7 * j) % len(paths)] for j in range(batch)]
        values = {p: (min(1.0, planner.get(p) * factor) if p.endswith(".p") else planner.get(p) * factor)
                  for p in chosen}
        try:
            expected = planner.task.with_values(values)
        except vaplan.PlanError:
            continue
        planner.update(values)
        assert_same_ladder(planner.levels(), vaplan.levels(expected))
    assert ties(planner.optimum().expected_cost, vaplan.optimum(planner.task).expected_cost)


NEVER = """
format: vaplan/1
name: never
start: s
subtasks: {A: a, B: b}
nodes:
  s: {subtask: A, autonomous: {cost: 1, next: [{to: back, p: 0.5}], failure_cost: 5},
                  manual: {cost: 6, next: [{to: t, p: 1}]}}
  back: {fixed: {cost: 1, next: [{to: s, p: 1}]}}
  t: {subtask: B, autonomous: {cost: 1, next: [{to: t, p: 0.5}, {to: G, p: 0.3}], failure_to: s},
                  manual: {cost: 4, next: [{to: G, p: 1}]}}
  G: {goal: true}
"""


def test_online_restarts_never_finishing_level_and_lone_retry():
    """An update that makes a level never finish (E = inf), and one that leaves a group only retrying
    itself (no cut: the ladder is recomputed, then kept on the cut graph again once it is back)."""
    task = vaplan.loads_task(NEVER)
    planner = OnlinePlanner(task)
    assert planner._restart is not None
    assert_same_ladder(planner.levels(), vaplan.levels(task))
    inf = float("inf")
    planner.update({"nodes.s.autonomous.next[0].p": 1.0})  # s -> back -> s w.p. 1 under A autonomous
    got = planner.levels()
    assert inf in [lv.expected_cost for lv in got.levels]
    assert_same_ladder(got, vaplan.levels(planner.task))
    planner.update({"nodes.s.autonomous.next[0].p": 0.5})
    assert inf not in [lv.expected_cost for lv in planner.levels().levels]
    assert_same_ladder(planner.levels(), vaplan.levels(planner.task))
    planner.update({"nodes.t.autonomous.next[1].p": 0.1})
    planner.update({"nodes.t.autonomous.next[0].p": 0.9})
    assert_same_ladder(planner.levels(), vaplan.levels(planner.task))
    lone = vaplan.loads_task(NEVER.replace("{to: t, p: 0.5}, {to: G, p: 0.3}], failure_to: s",
                                           "{to: t, p: 0.5}], failure_cost: 3"))
    planner = OnlinePlanner(lone)
    assert planner._restart is not None
    for p in (1.0, 0.3, 0.7):  # 1.0: t only retries itself under B autonomous
        planner.update({"nodes.t.autonomous.next[0].p": p})
        assert_same_ladder(planner.levels(), vaplan.levels(planner.task))
        assert planner._restart.stale == (p == 1.0)


@settings(max_examples=300, deadline=None)
@given(data=st.data(), k=st.integers(1, 8))
def test_online_vectorised_greedy_choice_is_the_tie_rule(data, k):
    """The levels' choices taken at once equal the batch ladder's pass (first candidate unless a
    later one is lower beyond the tie rule), on scores clustered around the tie tolerance."""
    from vaplan.analysis.online import _choices
    from vaplan.planners.vapplus import _first_lowest

    base = data.draw(st.sampled_from([1.0, 47.3]))
    value = st.one_of(st.just(np.inf), st.just(0.0), st.sampled_from(
        [0.0, 1e-16, 3e-13, 4e-10, 9e-10, 1e-9, 1.1e-9, 2e-9, 2.5e-9, 3.3e-9, 3.9e-9, 4.1e-9, 1e-6, 1.0]).map(lambda r: base * (1 + r)))
    S = np.array([[data.draw(value) for _ in range(k)] for _ in range(k)])
    used = np.array([[data.draw(st.booleans()) for _ in range(k)] for _ in range(k)])
    used[np.arange(k), np.array([data.draw(st.integers(0, k - 1)) for _ in range(k)])] = False
    got = _choices(S, used)
    for L in range(k):
        cand = np.flatnonzero(~used[L])
        assert got[L] == cand[_first_lowest(S[L, cand])], (S[L], used[L])
