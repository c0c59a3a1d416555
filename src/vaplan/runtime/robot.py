"""The narrow robot interface the executive needs: tell the robot to hold still (Sec. 4.1.18).

The thesis' manual mode has "a non-acting state in which the arm will be held in a steady state";
the executive puts the robot there *before anything else* on hold, stop, a module exception or a
timeout. Anything with a ``hold()`` method fits; ``resume()`` is optional.
"""

from __future__ import annotations

import threading
from typing import Protocol, runtime_checkable

__all__ = ["Robot", "NullRobot", "RecordingRobot", "SimRobot"]


@runtime_checkable
class Robot(Protocol):
    def hold(self) -> None:
        """Stop moving and hold the current pose (must be quick and must not raise)."""


class NullRobot:
    """A robot side with nothing to stop (pure software tasks, simulations)."""

    def hold(self) -> None:
        pass

    def resume(self) -> None:
        pass


class RecordingRobot:
    """Remembers each call with a sequence number shared with nothing else; useful to check ordering
    (``calls`` is a list of ``"hold"``/``"resume"``)."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self._lock = threading.Lock()

    def hold(self) -> None:
        with self._lock:
            self.calls.append("hold")

    def resume(self) -> None:
        with self._lock:
            self.calls.append("resume")


class SimRobot:
    """A simulated robot side whose ``hold()`` freezes paced simulated modules until ``resume()``
    (``held`` is the event they wait on; ``calls`` lists ``"hold"``/``"resume"``)."""

    def __init__(self) -> None:
        self.held = threading.Event()
        self.calls: list[str] = []

    def hold(self) -> None:
        self.held.set()
        self.calls.append("hold")

    def resume(self) -> None:
        self.held.clear()
        self.calls.append("resume")
