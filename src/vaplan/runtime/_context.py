"""What a module sees when the executive calls it (re-exported by :mod:`vaplan.runtime.executive`)."""

from __future__ import annotations

from typing import Any

__all__ = ["ExecutionContext"]


class ExecutionContext:
    """What a module sees: where it runs, which outcome group it follows, and the interfaces.

    ``successors`` are the nodes the module may report (the outcomes of the followed group);
    ``attempt`` is 1 + the trial's restarts so far; ``visit`` counts this node's executions in the
    trial (1 on the first; a loop or a failure transition back here makes it 2, ...); ``retry``
    counts the retries of this execution; ``features`` is a dict the module may fill with sensor
    readings (recorded as JSON).
    """

    __slots__ = ("executive", "task", "trial_id", "node", "subtask", "description", "mode", "group",
                 "successors", "attempt", "retry", "operator", "robot", "features", "trial_index",
                 "operator_id", "condition", "visit")

    def __init__(self, executive, task, trial_id, node, subtask, description, mode, group, successors,
                 attempt, retry, operator, robot, trial_index, operator_id, condition, visit=1):
        self.executive = executive
        self.task = task
        self.trial_id = trial_id
        self.node = node
        self.subtask = subtask
        self.description = description
        self.mode = mode
        self.group = group
        self.successors = successors
        self.attempt = attempt
        self.retry = retry
        self.operator = operator
        self.robot = robot
        self.features: dict[str, Any] = {}
        self.trial_index = trial_index
        self.operator_id = operator_id
        self.condition = condition
        self.visit = visit

    def __repr__(self) -> str:
        return (f"ExecutionContext(node={self.node!r}, subtask={self.subtask!r}, mode={self.mode!r}, "
                f"group={self.group}, visit={self.visit})")
