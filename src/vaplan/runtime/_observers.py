"""The executive's observers: displays, mode indicators and loggers that watch every module
execution without wrapping the modules (py_trees-style visitors)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from vaplan.errors import PlanError

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.runtime._context import ExecutionContext

__all__ = ["Observers"]

Handle = tuple[Any, Any, Any]  # (observer, module_started, module_finished)


class Observers:
    """The observer handles (copied on write: safe while a trial runs) and the calls into them; an
    observer's exception goes to ``log`` (kind ``observer-error``) and never stops the trial."""

    __slots__ = ("handles", "_log")

    def __init__(self, log: Callable[[str, Mapping[str, Any]], None]) -> None:
        self.handles: list[Handle] = []
        self._log = log

    def add(self, observer: Any, module_started: Any, module_finished: Any) -> Handle:
        """Add an observer (an object, or the callbacks); returns its handle."""
        start = module_started if module_started is not None else getattr(observer, "module_started", None)
        finish = module_finished if module_finished is not None else getattr(observer, "module_finished", None)
        if start is None and finish is None:
            raise PlanError("an observer needs module_started and/or module_finished")
        handle = (observer, start, finish)
        self.handles = [*self.handles, handle]
        return handle

    def remove(self, handle: Any) -> None:
        """Drop an observer by its handle or its object."""
        self.handles = [h for h in self.handles if h is not handle and h[0] is not handle]

    def started(self, ctx: ExecutionContext) -> None:
        """Tell every observer a module is about to run."""
        self._notify(1, (ctx,))

    def finished(self, ctx: ExecutionContext, event: Mapping[str, Any]) -> None:
        """Tell every observer an execution's event was recorded."""
        self._notify(2, (ctx, event))

    def _notify(self, which: int, args: tuple[Any, ...]) -> None:
        for handle in self.handles:
            fn = handle[which]
            if fn is not None:
                try:
                    fn(*args)
                except Exception as exc:  # noqa: BLE001 - a display must never stop the robot's trial
                    self._log("observer-error", {"error": f"{type(exc).__name__}: {exc}"})
