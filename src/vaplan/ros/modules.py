"""The robot side of the ROS executive: serve a module as a ``vaplan_msgs/ModuleAction`` action.

A module function takes the goal (``task``, ``node``, ``subtask``, ``mode``, ``successors``,
``trial_id``, ``attempt``) and a :class:`Report` handle (``report.progress(0.5, "moving")``,
``report.cancelled``) and returns what an executive module returns: a successor id or
``Success(to, duration)``, ``Retry(reason)``, ``Fault(reason)``. :class:`ModuleServer` turns that
into the action result (``result``, ``outcome``, ``cost``); the measured cost is the function's own
``duration`` when it gives one, else the wall time of the call. An exception is a ``fault`` result.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

from vaplan.ros._debian import enable
from vaplan.ros.msgs import ros1_messages
from vaplan.runtime.outcomes import Fault, Retry, Success

__all__ = ["ModuleServer", "Report", "serve_modules"]


class Report:
    """What a served module can do while it runs: send progress, see a cancel request."""

    def __init__(self, server: Any, feedback_cls: type):
        self._server, self._cls = server, feedback_cls
        self.features: dict[str, Any] = {}

    def progress(self, fraction: float, message: str = "") -> None:
        self._server.publish_feedback(self._cls(progress=float(fraction), message=message))

    @property
    def cancelled(self) -> bool:
        return bool(self._server.is_preempt_requested())


class ModuleServer:
    """One action server ``name`` running ``fn(goal, report)`` per goal.

    Examples
    --------
    >>> from vaplan.ros.modules import ModuleServer                  # doctest: +SKIP
    >>> ModuleServer("/vaplan/modules/ID/autonomous",
    ...              lambda goal, report: goal.successors[0])         # doctest: +SKIP
    """

    def __init__(self, name: str, fn: Callable[[Any, Report], Any]):
        enable()
        ros1_messages()
        import actionlib
        from vaplan_msgs.msg import ModuleAction, ModuleFeedback, ModuleResult

        self.name, self.fn = name, fn
        self._Result, self._Feedback = ModuleResult, ModuleFeedback
        self.server = actionlib.SimpleActionServer(name, ModuleAction, execute_cb=self._execute, auto_start=False)
        self.server.start()
        self.goals = 0

    def _execute(self, goal: Any) -> None:
        self.goals += 1
        report = Report(self.server, self._Feedback)
        t0 = time.monotonic()
        try:
            out = self.fn(goal, report)
        except Exception as exc:  # noqa: BLE001 - a module's exception is a fault result
            out = Fault(f"exception: {type(exc).__name__}: {exc}")
        wall = time.monotonic() - t0
        if report.cancelled:
            self.server.set_preempted(self._Result(result="fault", reason="cancelled", cost=wall))
            return
        res = self._Result()
        if isinstance(out, str):
            out = Success(out)
        if isinstance(out, Success):
            res.result, res.outcome = "success", out.to
        elif isinstance(out, Retry):
            res.result, res.reason = "retry", out.reason
        elif isinstance(out, Fault):
            res.result, res.reason = "fault", out.reason
        else:
            res.result, res.reason = "fault", f"module returned {type(out).__name__}"
        dur = getattr(out, "duration", None)
        res.cost = float(dur) if dur is not None else wall
        res.features = json.dumps(report.features) if report.features else ""
        self.server.set_succeeded(res)


def serve_modules(task, modules: dict[tuple[str, str], Callable[[Any, Report], Any]], *,
                  namespace: str = "/vaplan/modules") -> list[ModuleServer]:
    """Start one :class:`ModuleServer` per ``(subtask or node, mode)`` of ``modules``."""
    for key, _mode in modules:
        if key not in task.subtasks and key not in task.nodes:
            raise ValueError(f"{key!r} is neither a subtask nor a node of {task.name!r}")
    return [ModuleServer(f"{namespace.rstrip('/')}/{key}/{mode}", fn) for (key, mode), fn in modules.items()]
