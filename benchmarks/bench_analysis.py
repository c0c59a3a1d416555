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


def _diagnostics() -> dict:
    from vaplan.analysis.diagnostics import diagnostics
    from vaplan.analysis.synth import random_task

    task = random_task(200, 20, seed=3, one_node_per_subtask=True)
    ops = {f"op{i}": random_task(200, 20, seed=3, one_node_per_subtask=True, scale=1 + 0.05 * i) for i in range(10)}
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        diagnostics(task, operators=ops)
        times.append(time.perf_counter() - t0)
    return {"benchmark": "thesis diagnostics, 200 nodes, K=20, 10 operator files", "median_s": float(np.median(times)),
            "target": "interactive (< 5 s)", "baseline": None, "ratio": None, "note": "3 repeats"}


def _sweep() -> dict:
    from vaplan.analysis import sweep
    from vaplan.analysis.synth import random_task

    tasks = {f"t{i}": random_task(300, 12, seed=i, one_node_per_subtask=True) for i in range(8)}
    t0 = time.perf_counter()
    sweep.plans_sweep(tasks, local="sync")
    seq = time.perf_counter() - t0
    t0 = time.perf_counter()
    sweep.plans_sweep(tasks, local="processes", workers=2)
    par = time.perf_counter() - t0
    return {"benchmark": "plans of 8 tasks (300 nodes, K=12): dask processes x2", "median_s": par,
            "target": "faster than sequential on 2 cores", "baseline": "sequential in-process",
            "ratio": seq / par if par else None, "note": "one run each (process start-up included)"}


def _predictor() -> dict:
    import random

    from vaplan.analysis.predict import Predictor
    from vaplan.data import Event
    from vaplan.model import loads_task

    task = loads_task("""
format: vaplan/1
name: b
start: b
subtasks: {PB: b}
nodes:
  b: {subtask: PB, autonomous: {cost: 1, next: [{to: G, p: 0.8}], failure_cost: 4},
                   manual: {cost: 3, next: [{to: G, p: 0.95}], failure_cost: 4}}
  G: {goal: true}
""")
    import tempfile

    from vaplan.data import open_store

    rng = random.Random(0)
    events = []
    for k in range(5000):
        x = rng.uniform(-2, 2)
        ok = rng.random() < 1 / (1 + np.exp(-2 * x))
        events.append(Event(trial_id=f"t{k}", node="b", subtask="PB", mode="autonomous", start=0, end=1,
                            result="success" if ok else "fault", next_node="G" if ok else "", features={"x": x}))
    store = open_store(tempfile.mkdtemp(prefix="vaplan-bench-") + "/t.db")
    store.add_events(events, task=task)
    table = store.events()
    store.close()
    t0 = time.perf_counter()
    pred = Predictor.fit(table, task)
    fit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for i in range(200):
        pred.updates({"x": (i % 40) / 10 - 2})
    upd = (time.perf_counter() - t0) / 200
    cal = pred.calibration["nodes.b.autonomous"]
    return {"benchmark": "predictor: P(success) per fresh reading (logistic regression)", "median_s": upd,
            "target": "<= 5 ms per reading", "baseline": None, "ratio": None,
            "note": f"fit on 5,000 executions {fit_s:.2f} s; held-out Brier {cal.brier:.3f} vs base rate "
                    f"{cal.brier_baseline:.3f}"}


def _online_restarts(n_nodes: int = 1000, k: int = 30, updates: int = 60) -> dict:
    """OnlinePlanner update + levels on a graph whose failures restart at the start (1 % of the groups)."""
    import dataclasses
    from types import MappingProxyType

    from vaplan.analysis import OnlinePlanner
    from vaplan.analysis.synth import random_task

    task = random_task(n_nodes, k, seed=2, one_node_per_subtask=True)
    rng = np.random.default_rng(1)
    nodes = {}
    for nid, node in task.nodes.items():
        modes = {name: dataclasses.replace(m, groups=tuple(
            dataclasses.replace(g, failure_to=task.start) if rng.random() < 0.01 else g for g in m.groups))
            for name, m in node.modes.items()}
        nodes[nid] = dataclasses.replace(node, modes=MappingProxyType(modes))
    task = dataclasses.replace(task, nodes=MappingProxyType(nodes), _cache={})
    planner = OnlinePlanner(task)
    paths = [p for p, _ in task.parameters()]
    times = []
    for _ in range(updates):
        path = paths[rng.integers(len(paths))]
        value = planner.get(path) * 0.9
        t0 = time.perf_counter()
        planner.update({path: value})
        planner.levels()
        times.append(time.perf_counter() - t0)
    return {"benchmark": f"online update + levels() with restarts, {n_nodes} nodes, K={k}",
            "median_s": float(np.median(times)), "target": "<= 1 ms", "baseline": None, "ratio": None,
            "note": "on loops the ladder is recomputed on the patched arrays (not incrementally)"}


def run() -> list[dict]:
    return [
        _online_restarts(),
        _online(1000, 30, one=True),
        _online(1000, 30, one=False),
        _online(10_000, 30, one=True, updates=60),
        _online(10_000, 30, one=False, updates=60),
        _sensitivity(),
        _uncertainty(),
        _diagnostics(),
        _sweep(),
        _predictor(),
    ]


if __name__ == "__main__":
    for row in run():
        print(row)
