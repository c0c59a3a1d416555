"""The console's module provider: manual modes go to the browser operator unless the provider
answers them itself, and simulated executions take real time, frozen while the robot holds."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

from vaplan.runtime import Fault

if TYPE_CHECKING:
    from vaplan.web.run_controller import RunController

__all__ = ["PacedModules", "answers_manual", "paced_sleep"]


def answers_manual(provider: Any, node: str) -> bool:
    """Whether a module provider answers ``node``'s manual mode itself, so the console must not
    prompt for it: its ``answers_manual`` attribute (a bool, or a callable taking the node id), or
    the older ``simulate_manual`` flag (simulated operators)."""
    flag = getattr(provider, "answers_manual", None)
    if flag is None:
        return bool(getattr(provider, "simulate_manual", False))
    return bool(flag(node)) if callable(flag) else bool(flag)


def paced_sleep(robot: Any, stop: threading.Event, seconds: float) -> bool:
    """Sleep ``seconds`` of robot time, frozen while ``robot.held`` is set; ``False`` on ``stop``."""
    left = seconds
    held = getattr(robot, "held", None)
    while left > 0:
        if stop.is_set():
            return False
        if held is not None and held.is_set():
            time.sleep(0.02)
            continue
        dt = min(0.02, left)
        time.sleep(dt)
        left -= dt
    return not stop.is_set()


class PacedModules:
    """Wraps a module provider for the console: runs manual modes through the browser operator
    unless the provider answers them itself (see :func:`answers_manual`), and paces simulated
    executions in real time (``speed`` wall seconds per unit of reported duration), pausing while
    the robot holds. (The mode indicator follows the executive's observer hook,
    :meth:`vaplan.runtime.Executive.add_observer`.)"""

    def __init__(self, inner: Any, controller: RunController, *, speed: float | None) -> None:
        self.inner = inner
        self.c = controller
        self.speed = speed

    @property
    def provides_recovery(self) -> bool:
        """The wrapped provider's recovery modules (e.g. the door cell's reset) reach the executive."""
        return bool(getattr(self.inner, "provides_recovery", False))

    def module_for(self, node: str, mode: str):
        inner = self.inner.module_for(node, mode) if self.inner is not None else None
        c = self.c
        if mode == "manual" and (inner is None or not answers_manual(self.inner, node)):
            return c.operator.perform
        if inner is None:
            return None
        speed = self.speed

        if not speed or (mode == "manual" and getattr(self.inner, "live_manual", False)):
            return inner  # a live human's manual module takes its own (wall) time

        def paced(ctx):
            out = inner(ctx)
            dur = getattr(out, "duration", None)
            if speed and dur:
                if not paced_sleep(c.robot, c.stop_requested, min(float(dur) * speed, 30.0)):
                    return Fault("stopped by operator", dur)
            return out
        return paced
