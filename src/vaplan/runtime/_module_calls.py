"""Calling a module: its timeout, a thread or an event loop, and every answer turned into an outcome.

A synchronous module without a timeout is called directly; with one it runs in a daemon thread
that is given up on at the deadline. A coroutine (or a module returning an awaitable) runs on the
executive's own event loop, cancelled at the deadline or on ``stop``. Whatever a module does, the
executive sees a :class:`~vaplan.runtime.outcomes.Success`, ``Retry`` or ``Fault``: an exception,
a timeout, an unknown successor or an answer of the wrong type becomes a fault, and the robot is
told to hold before anything else.
"""

from __future__ import annotations

import asyncio
import inspect
import threading
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any

from vaplan.runtime.outcomes import Fault, Retry, Success

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.runtime._context import ExecutionContext
    from vaplan.runtime._module_table import ModuleEntry
    from vaplan.runtime._transitions import Transitions
    from vaplan.runtime.executive import Executive

__all__ = ["ModuleCaller", "ModuleTimeout", "Times"]

_PLAIN = frozenset((str, Success, Retry, Fault))
_wall = time.time
_mono = time.monotonic

#: When an execution ran: ``(wall0, wall1, mono0, mono1)``.
Times = tuple[float, float, float, float]


class ModuleTimeout(Exception):
    """A module ran past its timeout."""

    def __init__(self, seconds: float) -> None:
        super().__init__(seconds)
        self.seconds = seconds


class ModuleCaller:
    """Calls the modules of one executive (its ``timeout``, its ``robot``, its stop flag), keeping
    the event loop that runs coroutine modules."""

    __slots__ = ("_executive", "_loop")

    def __init__(self, executive: Executive) -> None:
        self._executive = executive
        self._loop: asyncio.AbstractEventLoop | None = None

    def execute(self, entry: ModuleEntry | None, ctx: ExecutionContext,
                transitions: Transitions) -> tuple[Any, Times]:
        """Call the module; every answer becomes a Success, Retry or Fault (the robot told to hold on
        anything that is not a clean answer). Returns it with (wall0, wall1, mono0, mono1)."""
        wall0 = _wall()
        mono0 = _mono()
        robot = self._executive.robot
        out: Any  # the module's answer: a Success, Retry or Fault, or a bare successor id
        if entry is None:
            robot.hold()
            out = Fault(f"no {ctx.mode} module registered for node {ctx.node!r}")
        else:
            timeout = self._executive.timeout
            try:
                if entry.fast and timeout is None:
                    out = entry.fn(ctx)
                    if type(out) not in _PLAIN:
                        out = self._resolve(out, entry, timeout)
                else:
                    out = self.call(entry, ctx)
            except ModuleTimeout as exc:
                robot.hold()
                out = Fault(f"timeout after {exc.seconds:g} s")
            except Exception as exc:  # noqa: BLE001 - a module exception is a recorded fault
                robot.hold()
                out = Fault(f"exception: {type(exc).__name__}: {exc}")
        times = (wall0, _wall(), mono0, _mono())
        kind = type(out)
        if kind is str:
            out = Success(out)
            kind = Success
        if kind is Success:
            if out.to not in transitions.out_cost:
                robot.hold()
                out = Fault(f"module returned {out.to!r}, not a successor of {ctx.node!r} "
                            f"(expected one of {', '.join(transitions.successors)})", out.duration)
        elif kind is not Retry and kind is not Fault:
            robot.hold()
            out = Fault(f"module returned {type(out).__name__}, not a successor, Retry or Fault")
        return out, times

    def call(self, entry: ModuleEntry, ctx: ExecutionContext) -> Any:
        """The module's answer under its timeout (its own, else the executive's); raises
        :class:`ModuleTimeout` past it, and whatever the module raises."""
        timeout = entry.timeout if entry.timeout is not None else self._executive.timeout
        if entry.is_async:
            return self._run_async(entry.fn(ctx), timeout)
        if timeout is None:
            out = entry.fn(ctx)
        else:
            out = self._call_thread(entry.fn, ctx, timeout)
        return self._resolve(out, entry, timeout)

    def _resolve(self, out: Any, entry: ModuleEntry, timeout: float | None) -> Any:
        if inspect.isawaitable(out):
            return self._run_async(out, entry.timeout if entry.timeout is not None else timeout)
        return out

    def _call_thread(self, fn: Callable[[ExecutionContext], Any], ctx: ExecutionContext, timeout: float) -> Any:
        box: list = []

        def target() -> None:
            try:
                box.append((True, fn(ctx)))
            except BaseException as exc:  # noqa: BLE001 - reported as a fault
                box.append((False, exc))

        thread = threading.Thread(target=target, name=f"vaplan-module-{ctx.node}", daemon=True)
        thread.start()
        thread.join(timeout)
        if not box:
            raise ModuleTimeout(timeout)
        ok, value = box[0]
        if not ok:
            raise value
        return value

    def _run_async(self, awaitable: Awaitable[Any], timeout: float | None) -> Any:
        if self._loop is None or self._loop.is_closed():
            self._loop = asyncio.new_event_loop()
        return self._loop.run_until_complete(self._await(awaitable, timeout))

    async def _await(self, awaitable: Awaitable[Any], timeout: float | None) -> Any:
        task = asyncio.ensure_future(awaitable)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = 0.02 if deadline is None else max(0.0, min(0.02, deadline - time.monotonic()))
            done, _ = await asyncio.wait({task}, timeout=wait)
            if done:
                return task.result()
            if self._executive.stopping:
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
                return Fault("stopped by operator")
            if deadline is not None and timeout is not None and time.monotonic() >= deadline:
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
                raise ModuleTimeout(timeout)

    def close(self) -> None:
        """Close the event loop of the coroutine modules."""
        if self._loop is not None and not self._loop.is_closed():
            self._loop.close()
