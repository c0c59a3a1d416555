"""A plainly written recursive expected-cost evaluator: the reference the fast engine is tested against.

Deliberately independent of :mod:`vaplan.engine._compiled` (it reads the frozen model directly).
"""

from __future__ import annotations

from collections.abc import Iterable

from vaplan.model import Task

__all__ = ["reference_expected_costs"]


def reference_expected_costs(task: Task, autonomous: Iterable[str] = ()) -> dict[str, float]:
    """E(n) for every node under the plan (Eq. 3.13-3.15), by memoised recursion."""
    auto = set(autonomous)
    memo: dict[str, float] = {}

    def E(nid: str) -> float:
        if nid in memo:
            return memo[nid]
        node = task.nodes[nid]
        mode = node.mode_for(node.subtask in auto)
        if mode is None:
            value = 0.0
        else:
            options = []
            for g in mode.groups:
                success = sum(o.p for o in g.outcomes)
                options.append(
                    sum(o.p * (o.cost + E(o.to)) for o in g.outcomes)
                    + max(0.0, 1.0 - success) * g.failure_cost
                )
            value = mode.cost + min(options)
        memo[nid] = value
        return value

    for nid in task.topological_order[::-1]:
        E(nid)
    return {nid: memo[nid] for nid in task.nodes}
