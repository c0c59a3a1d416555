"""What the executive's loop needs of one (node, mode, group): the successors a module may report,
their outcome costs, and the failure path; and which group a mode follows under the current plan.

Built once per task version (an :class:`~vaplan.runtime.policies.Adaptive` policy re-plans on a new
task) and kept by identity, the task held so that its ``id`` stays unique.
"""

from __future__ import annotations

from vaplan.engine import chosen_groups
from vaplan.model import Task

__all__ = ["Transitions", "TransitionTables"]

_KEEP = 64  # task versions (and plans) kept before the caches start over


class Transitions:
    """The successors of one (node, mode, group), their costs, and its failure cost and node."""

    __slots__ = ("successors", "out_cost", "failure_cost", "failure_to")

    def __init__(self, successors: tuple[str, ...], out_cost: dict[str, float], failure_cost: float,
                 failure_to: str | None) -> None:
        self.successors = successors
        self.out_cost = out_cost
        self.failure_cost = failure_cost
        self.failure_to = failure_to


class TransitionTables:
    """``(node, mode, group) -> Transitions`` per task version, and the groups chosen per plan."""

    __slots__ = ("multi", "_tables", "_groups")

    def __init__(self, task: Task) -> None:
        #: whether any mode of the task has several outcome groups (else every group index is 0)
        self.multi = any(len(mode.groups) > 1 for node in task.nodes.values() for mode in node.modes.values())
        self._tables: dict[int, tuple[dict[tuple[str, str, int], Transitions], Task]] = {}
        self._groups: dict[tuple[int, tuple[str, ...]], dict[tuple[str, str], int]] = {}

    def table(self, task: Task) -> dict[tuple[str, str, int], Transitions]:
        """``(node, mode, group) -> Transitions`` of ``task``."""
        key = id(task)
        cached = self._tables.get(key)
        if cached is not None:
            return cached[0]
        table: dict[tuple[str, str, int], Transitions] = {}
        for node_id, node in task.nodes.items():
            for mode_name, mode in node.modes.items():
                for index, group in enumerate(mode.groups):
                    table[(node_id, mode_name, index)] = Transitions(
                        tuple(o.to for o in group.outcomes), {o.to: o.cost for o in group.outcomes},
                        group.failure_cost, group.failure_to)
        if len(self._tables) > _KEEP:
            self._tables.clear()
        self._tables[key] = (table, task)  # keep the task alive so id() stays unique
        return table

    def group(self, task: Task, node: str, mode: str, plan: tuple[str, ...]) -> int:
        """The group ``mode`` follows at ``node`` under ``plan`` (the engine's rule: the cheapest)."""
        if not self.multi:
            return 0
        key = (id(task), plan)
        groups = self._groups.get(key)
        if groups is None:
            if len(self._groups) > _KEEP:
                self._groups.clear()
            groups = self._groups[key] = chosen_groups(task, plan)
        return groups.get((node, mode), 0)
