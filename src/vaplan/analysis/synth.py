"""Random ``vaplan/1`` tasks of a given size, for tests and benchmarks of the analysis tools.

The graph is a layered chain-like DAG: node ``n{i}`` always reaches ``n{i+1}`` (so every node is
reachable from ``n0``) and may reach up to two more nodes within ``window`` positions ahead; the
last nodes reach the goal ``G``. Switchable nodes carry one of ``k`` subtasks; the others are fixed
steps. The task is validated by the core reader (:func:`vaplan.parse_task`).
"""

from __future__ import annotations

import numpy as np

from vaplan.model import Task, parse_task

__all__ = ["random_task", "annotated"]


def _mode(rng: np.random.Generator, i: int, n: int, window: int, grouped: bool, scale: float) -> dict:
    def next_list() -> list[dict]:
        targets = [f"n{i + 1}" if i + 1 < n else "G"]
        for _ in range(int(rng.integers(0, 3))):
            j = int(rng.integers(i + 1, min(i + window, n) + 1))
            t = f"n{j}" if j < n else "G"
            if t not in targets:
                targets.append(t)
        ps = rng.dirichlet(np.ones(len(targets) + 1))
        succ = float(rng.uniform(0.3, 0.98))
        ps = ps[:-1] / ps[:-1].sum() * succ
        return [{"to": t, "p": round(float(p), 6) or 1e-6, "cost": round(float(rng.uniform(0, 1) * scale), 4)}
                for t, p in zip(targets, ps, strict=True)]

    cost = round(float(rng.uniform(1, 10) * scale), 4)
    if grouped:
        return {"cost": cost, "groups": [{"next": next_list(), "failure_cost": round(float(rng.uniform(5, 60) * scale), 4)}
                                         for _ in range(2)]}
    return {"cost": cost, "next": next_list(), "failure_cost": round(float(rng.uniform(5, 60) * scale), 4)}


def random_task(n_nodes: int, k: int, *, seed: int = 0, window: int = 5, switchable_fraction: float = 1.0,
                one_node_per_subtask: bool = False, grouped_fraction: float = 0.0, scale: float = 1.0) -> Task:
    """A random valid task with ``n_nodes`` non-goal nodes and ``k`` switchable subtasks.

    Parameters
    ----------
    n_nodes, k : int
        Size. ``k <= n_nodes``.
    seed : int
        Seed of the NumPy generator (the task is a pure function of the arguments).
    window : int
        How far ahead (in node index) an outcome may jump.
    switchable_fraction : float
        Fraction of nodes offering both modes (at least ``k``); the rest are fixed steps.
    one_node_per_subtask : bool
        Give each subtask exactly one switchable node (the Bellman-decomposable case of
        :func:`vaplan.optimum`); otherwise subtasks label several nodes.
    grouped_fraction : float
        Fraction of modes written with two outcome ``groups`` (Models I/II).
    """
    if not 1 <= k <= n_nodes:
        raise ValueError("need 1 <= k <= n_nodes")
    rng = np.random.default_rng(seed)
    n_sw = k if one_node_per_subtask else max(k, int(round(switchable_fraction * n_nodes)))
    sw_nodes = set(rng.choice(n_nodes, size=n_sw, replace=False).tolist())
    labels = list(range(k)) + ([] if one_node_per_subtask else rng.integers(0, k, n_sw - k).tolist())
    rng.shuffle(labels)
    label_of = dict(zip(sorted(sw_nodes), labels, strict=True))
    nodes: dict[str, dict] = {}
    for i in range(n_nodes):
        g = lambda: bool(rng.random() < grouped_fraction)  # noqa: E731
        if i in label_of:
            nodes[f"n{i}"] = {
                "subtask": f"P{label_of[i]}",
                "autonomous": _mode(rng, i, n_nodes, window, g(), scale),
                "manual": _mode(rng, i, n_nodes, window, g(), scale),
            }
        else:
            nodes[f"n{i}"] = {"fixed": _mode(rng, i, n_nodes, window, g(), scale)}
    nodes["G"] = {"goal": True}
    doc = {
        "format": "vaplan/1",
        "name": f"random {n_nodes} nodes, K={k}, seed {seed}",
        "units": "s",
        "start": "n0",
        "subtasks": {f"P{j}": f"subtask {j}" for j in range(k)},
        "nodes": nodes,
    }
    return parse_task(doc, source=f"<random_task seed={seed}>")


def annotated(task: Task, *, n: int = 20, spread: float = 0.2) -> Task:
    """``task`` with fitted-looking annotations on every mode: execution count ``n`` and a
    ``cost_ci`` of +-``spread`` around the cost (what :func:`vaplan.analysis.uncertainty` samples)."""
    from vaplan.model import task_to_dict

    d = task_to_dict(task)
    for node in d["nodes"].values():
        for m in node.values():
            if isinstance(m, dict) and ("next" in m or "groups" in m):
                c = m.get("cost", 0)
                m["n"] = n
                m["cost_ci"] = [c * (1 - spread), c * (1 + spread)]
    return parse_task(d, source=task.source)
