"""Benchmarks of vaplan.analysis: online re-planning per update, sensitivity, Monte Carlo."""

from __future__ import annotations

import time

import numpy as np


def _online(n_nodes: int, k: int, *, one: bool, updates: int = 200) -> dict:
    import vaplan
    from vaplan.analysis import OnlinePlanner
    from vaplan.analysis.synth import random_task

    task = random_task(n_nodes, k, seed=2, one_node_per_subtask=one)
    planner = OnlinePlanner(task)
    rng = np.random.default_rng(0)
    paths = [p for p, _ in task.parameters()]
    times = []
    for _ in range(updates):
        path = paths[rng.integers(len(paths))]
        value = planner.get(path) * 0.9
        t0 = time.perf_counter()
        planner.update({path: value})
        planner.levels()
        if one:
            planner.optimum()
        times.append(time.perf_counter() - t0)
    # baseline: full recomputation of the same result
    base = []
    for _ in range(5):
        t0 = time.perf_counter()
        t = planner.task
        t._cache.clear()
        vaplan.levels(t)
        if one:
            vaplan.optimum(t)
        base.append(time.perf_counter() - t0)
    med, bmed = float(np.median(times)), float(np.median(base))
    what = "levels()+optimum()" if one else "levels() (optimum needs branch and bound: full)"
    target = "<= 1 ms" if n_nodes <= 1000 else "<= 10 ms"
    return {"benchmark": f"online update + {what}, {n_nodes} nodes, K={k}, "
                         f"{'one node' if one else 'several nodes'} per subtask",
            "median_s": med, "target": target, "baseline": "vaplan.levels/optimum from scratch",
            "ratio": bmed / med if med else None, "note": f"{updates} random single-parameter updates"}


def _sensitivity() -> dict:
    from vaplan.analysis import sensitivity
    from vaplan.analysis.synth import random_task

    task = random_task(200, 10, seed=1, one_node_per_subtask=True, grouped_fraction=0.2)
    sensitivity(random_task(10, 3, seed=0))  # warm the compiled kernels
    t0 = time.perf_counter()
    res = sensitivity(task)
    dt = time.perf_counter() - t0
    return {"benchmark": f"sensitivity, 200 nodes, K=10, {len(res.parameters)} parameters", "median_s": dt,
            "target": "exact intervals for every parameter", "baseline": None, "ratio": None, "note": "one run"}


def _uncertainty() -> dict:
    from vaplan.analysis import uncertainty
    from vaplan.analysis.synth import random_task
    from vaplan.model import parse_task, task_to_dict

    d = task_to_dict(random_task(1000, 30, seed=1, one_node_per_subtask=True))
    for node in d["nodes"].values():
        for m in node.values():
            if isinstance(m, dict) and "next" in m:
                c = m.get("cost", 0)
                m["n"] = 20
                m["cost_ci"] = [c * 0.8, c * 1.2]
    task = parse_task(d)
    uncertainty(task, samples=50)
    t0 = time.perf_counter()
    uncertainty(task, samples=10_000)
    dt = time.perf_counter() - t0
    return {"benchmark": "uncertainty: 10,000 posterior samples, 1,000 nodes, K=30", "median_s": dt,
            "target": "<= 10 s", "baseline": None, "ratio": None, "note": "one run (31 level plans + optimum per sample)"}


def run() -> list[dict]:
    return [
        _online(1000, 30, one=True),
        _online(1000, 30, one=False),
        _online(10_000, 30, one=True, updates=60),
        _online(10_000, 30, one=False, updates=60),
        _sensitivity(),
        _uncertainty(),
    ]


if __name__ == "__main__":
    for row in run():
        print(row)
