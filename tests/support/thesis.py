"""Random tasks whose failures go somewhere, and the thesis reading written plainly (the reference
:mod:`vaplan.engine.thesis` is tested against)."""

from __future__ import annotations

import math

import numpy as np

import vaplan
from vaplan.model import parse_task
from vaplan.testing import random_task_dict

__all__ = ["with_failures", "thesis_reference", "finish_constants", "REGRASP"]

#: A regrasp loop made of outcomes: a task with no thesis reading.
REGRASP = """\
name: regrasp
start: S
subtasks: {g: grasp}
nodes:
  S: {fixed: {next: [{to: grasp, p: 1}]}}
  grasp: {subtask: g, autonomous: {cost: 1, next: [{to: check, p: 0.9}]}, manual: {cost: 3, next: [{to: G, p: 1}]}}
  check: {fixed: {next: [{to: G, p: 0.5}, {to: grasp, p: 0.5}]}}
  G: {goal: true}
"""


def with_failures(seed: int, n: int, k: int, *, back_absent: bool) -> vaplan.Task:
    """A random acyclic task whose groups' failures go somewhere: ahead (a later node) or back (an
    earlier node or the node itself), with a failure cost or without one. ``back_absent=False``
    gives every failure that goes back a failure cost, so the thesis reading needs no fixed point."""
    doc = random_task_dict(seed, n_nodes=n, n_subtasks=k, group_prob=0.3)
    rng = np.random.default_rng([seed, 7])
    ids = list(doc["nodes"])
    for i, nid in enumerate(ids):
        node = doc["nodes"][nid]
        for key in ("fixed", "autonomous", "manual"):
            m = node.get(key)
            if m is None:
                continue
            for g in m.get("groups", [m]):
                r = rng.random()
                if r < 0.3:
                    continue  # the failure ends the task
                back = r < 0.65
                g["failure_to"] = ids[int(rng.integers(i + 1))] if back else ids[int(rng.integers(i + 1, n))]
                if rng.random() < 0.5 and (back_absent or not back):
                    g.pop("failure_cost", None)
                elif g.get("failure_cost", 0) == 0:
                    g["failure_cost"] = 1.5
    return parse_task(doc, source=f"failures(seed={seed})", warn=False)


def thesis_reference(task: vaplan.Task, auto: set[str], constants: dict[str, float] | None = None) -> dict:
    """Eq. 3.8 read plainly, back to front over the outcomes: a failure with a failure cost, or
    with nowhere to go, ends the task at that cost; one without a cost that goes to ``t`` costs
    ``E(t)``: computed here when ``t`` is ahead, ``constants[t]`` when given (a failure back)."""
    E: dict[str, float] = {}

    def value(nid: str) -> float:
        if nid in E:
            return E[nid]
        node = task.nodes[nid]
        if node.is_goal:
            E[nid] = 0.0
            return 0.0
        mode = node.mode_for(node.subtask in auto)
        best = math.inf
        for g in mode.groups:
            fail = max(0.0, 1.0 - sum(o.p for o in g.outcomes))
            if g.failure_cost > 0 or g.failure_to is None or fail == 0.0:
                c_f = g.failure_cost
            elif constants is not None and g.failure_to in constants:
                c_f = constants[g.failure_to]
            else:
                c_f = value(g.failure_to)
            v = mode.cost + sum(o.p * (o.cost + value(o.to)) for o in g.outcomes) + (fail * c_f if fail else 0.0)
            best = min(best, v)
        E[nid] = best
        return best

    for nid in task.nodes:
        value(nid)
    return E


def finish_constants(task: vaplan.Task, auto) -> dict[str, float]:
    """The thesis' derived constants of a plan: E(t) of its finish reading (the engine's loop solver,
    itself checked against Storm and the plain reference) at every target t of a failure without a
    failure cost."""
    fin = vaplan.expected_cost(task, list(auto)).nodes
    return {g.failure_to: fin[g.failure_to] for node in task.nodes.values() for m in node.modes.values()
            for g in m.groups if g.failure_to is not None and g.failure_cost == 0}
