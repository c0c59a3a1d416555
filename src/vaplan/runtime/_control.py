"""Hold, resume and stop (thesis Sec. 4.1.18: the hold state): the executive's flags and the time held.

The commands arrive from any thread (an operator interface, the console, a ROS topic); the
executive's thread reads the flags before every node, waits out a hold there, and writes the time
held as hold rows, never as module time (:class:`HeldSpans`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from vaplan.errors import PlanError
from vaplan.runtime.operator import OperatorInterface
from vaplan.runtime.robot import Robot

__all__ = ["Control", "HeldSpans", "HeldPiece"]

_wall = time.time
_mono = time.monotonic

#: One held piece of a monotonic window: ``(mono0, mono1, wall0, wall1, reason)``.
HeldPiece = tuple[float, float, float, float, str | None]


class HeldSpans:
    """The executive's held spans, taken window by window in time order: each execution takes the
    held time inside it, each step first takes what was held since the last window, so every held
    second is recorded once. Thread-safe: ``begin`` / ``end`` come from any thread, ``take`` from
    the executive's."""

    __slots__ = ("_lock", "_open", "_closed", "_mark", "pending")

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._open: tuple[float, float, str | None] | None = None  # (mono, wall, reason)
        self._closed: list[tuple[float, float, float, str | None]] = []  # (mono0, mono1, wall0, reason)
        self._mark = -math.inf  # the end of the last window taken
        self.pending = False  # a span is open or not yet taken (a plain flag, read without the lock)

    def begin(self, reason: str | None) -> None:
        with self._lock:
            if self._open is None:
                self._open = (_mono(), _wall(), reason)
                self.pending = True

    def end(self) -> None:
        with self._lock:
            if self._open is not None:
                mono0, wall0, reason = self._open
                self._closed.append((mono0, _mono(), wall0, reason))
                self._open = None

    def take(self, since: float, until: float) -> list[HeldPiece]:
        """The held pieces inside the monotonic window ``[since, until]`` not taken before (an open
        span counts up to ``until``)."""
        with self._lock:
            since = max(since, self._mark)
            self._mark = max(self._mark, until)
            spans = list(self._closed)
            if self._open is not None:
                mono0, wall0, reason = self._open
                spans.append((mono0, until, wall0, reason))
            pieces = []
            for mono0, mono1, wall0, reason in spans:
                low, high = max(since, mono0), min(until, mono1)
                if high > low:
                    pieces.append((low, high, wall0 + (low - mono0), wall0 + (high - mono0), reason))
            self._closed = [span for span in self._closed if span[1] > until]
            self.pending = self._open is not None or bool(self._closed)
            return pieces

    def since_last(self) -> list[HeldPiece]:
        """Everything held since the last window taken, up to now."""
        return self.take(-math.inf, _mono())


class Control:
    """The hold and stop flags (plain attributes: set from any thread, read every step), the held
    spans, and whether the operator interface has to be polled between nodes."""

    __slots__ = ("holding", "stopping", "spans", "polls")

    def __init__(self, operator: OperatorInterface) -> None:
        self.holding = False
        self.stopping = False
        self.spans = HeldSpans()
        self.polls = type(operator).poll is not OperatorInterface.poll

    def apply(self, word: str, reason: str | None, robot: Robot) -> None:
        """Carry out ``hold`` / ``resume`` / ``stop``; hold and stop tell the robot first."""
        if word == "hold":
            robot.hold()
            self.holding = True
            self.spans.begin(reason)
        elif word == "stop":
            robot.hold()
            self.stopping = True
            self.spans.end()
        elif word == "resume":
            self.spans.end()
            self.holding = False
            resume = getattr(robot, "resume", None)
            if resume is not None:
                resume()
        else:
            raise PlanError(f"unknown command {word!r}; use hold, resume or stop")

    def wait(self, operator: OperatorInterface, command: Callable[[str], None]) -> None:
        """Take a polled command, then wait out a hold (until ``resume`` or ``stop``)."""
        if self.polls:
            word = operator.poll()
            if word:
                command(word)
        while self.holding and not self.stopping:
            word = operator.wait_command(0.05)
            if word:
                command(word)
