"""Which callable runs a node in a mode: the registered modules and the provider behind them.

A node's module is looked up, in order, as registered for the node, registered for its subtask,
then asked of the provider (an object with ``module_for(node, mode)``). A provider is asked for
recovery modules only when it says it has them (``provides_recovery = True``); others answer every
mode. Lookups are cached until the next registration.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

from vaplan._checks import check_callable, did_you_mean
from vaplan.errors import PlanError
from vaplan.model import RECOVERY, Task

__all__ = ["ModuleEntry", "ModuleTable"]


class ModuleEntry:
    """One module: the callable, whether it is a coroutine function, its own timeout, and whether it
    can be called directly (synchronous and without a timeout of its own)."""

    __slots__ = ("fn", "is_async", "timeout", "fast")

    def __init__(self, fn: Callable[..., Any], timeout: float | None) -> None:
        self.fn = fn
        self.is_async = inspect.iscoroutinefunction(fn) or inspect.iscoroutinefunction(type(fn).__call__)
        self.timeout = timeout
        self.fast = not self.is_async and timeout is None


class ModuleTable:
    """The modules of one task: ``{(subtask_or_node, mode): callable}`` registered, and a provider."""

    __slots__ = ("task", "provider", "recovers", "_provider_recovers", "_registered", "_resolved")

    def __init__(self, task: Task, modules: Any) -> None:
        self.task = task
        self.provider = modules if modules is not None and hasattr(modules, "module_for") else None
        self._provider_recovers = bool(getattr(self.provider, "provides_recovery", False))
        self.recovers = self._provider_recovers  # some node may have a recovery module
        self._registered: dict[tuple[str, str], ModuleEntry] = {}
        self._resolved: dict[tuple[str, str], ModuleEntry | None] = {}
        if modules is not None and self.provider is None:
            for (key, mode), fn in dict(modules).items():
                self.add(key, mode, fn, None)

    def add(self, key: str, mode: str, fn: Any, timeout: float | None) -> None:
        """Register ``fn`` as the ``mode`` module of ``key`` (a subtask or a node)."""
        check_callable(fn, f"the {mode} module of {key!r}", error=PlanError)
        self._registered[(key, mode)] = ModuleEntry(fn, timeout)
        self.recovers |= mode == RECOVERY
        self._resolved.clear()

    def register(self, key: str, modes: dict[str, Any], timeout: float | None, *,
                 named: Mapping[str, Any] | None = None) -> None:
        """Register the modules of ``modes`` (``mode -> callable or None``) for a subtask or a node,
        then those of ``named``, the task's own modes by name."""
        if key not in self.task.subtasks and key not in self.task.nodes:
            raise PlanError(f"{key!r} is neither a subtask nor a node of {self.task.name!r}")
        named = named or {}
        for mode in named:
            if mode not in self.task.modes:
                raise PlanError(f"{mode!r} is not a mode of {self.task.name!r}{did_you_mean(mode, self.task.modes)}")
        for mode, fn in (*modes.items(), *named.items()):
            if fn is not None:
                self.add(key, mode, fn, timeout)

    def entry(self, node: str, mode: str) -> ModuleEntry | None:
        """The module of ``node`` in ``mode``, or ``None`` when there is none."""
        key = (node, mode)
        try:
            return self._resolved[key]
        except KeyError:
            pass
        found = self._registered.get(key)
        if found is None:
            subtask = self.task.nodes[node].subtask
            found = self._registered.get((subtask, mode)) if subtask is not None else None
        if found is None and self.provider is not None and (mode != RECOVERY or self._provider_recovers):
            fn = self.provider.module_for(node, mode)
            found = ModuleEntry(fn, None) if fn is not None else None
        self._resolved[key] = found
        return found
