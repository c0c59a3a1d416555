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
        assert planner.levels() == vaplan.levels(expected)
        got, fresh = planner.optimum(), vaplan.optimum(expected)
        assert ties(got.expected_cost, fresh.expected_cost)
