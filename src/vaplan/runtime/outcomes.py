"""What a module returns: the successor node taken, a retry, or a fault (thesis Sec. 6.2).

A module (autonomous, manual or a fixed step) is a plain or ``async`` callable taking an
:class:`~vaplan.runtime.executive.ExecutionContext`. It returns one of

- a node id (``str``) or :class:`Success` -- the successor it reached (must be an outcome of the mode);
- :data:`RETRY` or :class:`Retry` -- a soft error: the module is run again (Sec. 6.2 "soft errors");
- :class:`Fault` (or :func:`fault`) -- a hard fault with a reason (collision, drop, tracking lost).

Each may carry ``duration``: seconds the execution took on the module's own clock. Simulated modules
report it (so a simulated run does not sleep); real modules leave it ``None`` and the executive
measures wall-clock time.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Success", "Retry", "Fault", "RETRY", "fault", "SUCCESS", "RETRY_RESULT", "FAULT", "ABORTED"]

SUCCESS = "success"
RETRY_RESULT = "retry"
FAULT = "fault"
#: A trial result (never a module's): a per-trial attempt cap ended the trial.
ABORTED = "aborted"


@dataclass(frozen=True, slots=True)
class Success:
    """The module reached successor node ``to``."""

    to: str
    duration: float | None = None


@dataclass(frozen=True, slots=True)
class Retry:
    """A soft error: the executive re-runs the module (counted against the retry cap)."""

    reason: str = ""
    duration: float | None = None


@dataclass(frozen=True, slots=True)
class Fault:
    """A hard fault: by default it ends the trial, the task's failure cost standing for the loss."""

    reason: str = "fault"
    duration: float | None = None


#: The plain retry outcome.
RETRY = Retry()


def fault(reason: str, *, duration: float | None = None) -> Fault:
    """A hard fault with ``reason`` (shorthand for :class:`Fault`)."""
    return Fault(str(reason), duration)
