"""The data every job of a sweep needs: shipped once per worker, built once per process.

A :class:`Shared` is pickled once and addressed by its content hash; a worker plugin installs it on
every worker (also those that join or restart mid-sweep) and jobs carry only a :class:`Ref` to it.
Each process builds the value (when a ``build`` function is given) the first time a job needs it and
keeps it (a small LRU cache); the client's own value seeds its cache, so in-process runs build
nothing.
"""

from __future__ import annotations

import hashlib
import pickle
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

__all__ = ["Shared", "Ref", "task_shared", "received", "cpu_seconds", "install", "uninstall", "RECEIVED"]

#: content key -> how many times a :class:`Shared` payload was unpickled in this process.
RECEIVED: dict[str, int] = {}

_VALUES: OrderedDict[str, Any] = OrderedDict()  # content key -> built value, per process (LRU)
_MAX_VALUES = 8
_PAYLOADS: dict[str, Shared] = {}  # content key -> payload installed on this worker
_BUILD = threading.RLock()  # one build at a time: two threads must not parse the same task twice


def _qualname(fn) -> str:
    return "" if fn is None else f"{fn.__module__}.{fn.__qualname__}"


class Shared:
    """Data every job of a sweep needs, shipped once per worker and built once per process.

    ``payload`` (picklable) travels; ``build(payload)`` (a module-level function) runs on the
    worker the first time a job needs the value and is cached under the content hash ``key``.
    ``value=`` seeds this process's cache (the client's own object, so in-process runs build
    nothing).

    Parameters
    ----------
    payload : object
        The picklable data shipped to the workers.
    build : callable or None, default None
        ``build(payload)`` gives the value the jobs receive (None: the payload itself).
    value : object, optional
        This process's value, seeding its cache.
    """

    __slots__ = ("key", "build", "payload")

    def __init__(self, payload: Any, build: Callable[[Any], Any] | None = None, *, value: Any = None):
        self.payload = payload
        self.build = build
        blob = pickle.dumps((_qualname(build), payload), protocol=5)
        self.key = hashlib.blake2b(blob, digest_size=16).hexdigest()
        if value is not None:
            _remember(self.key, value)

    def __getstate__(self):
        return (self.key, self.build, self.payload)

    def __setstate__(self, state) -> None:
        self.key, self.build, self.payload = state
        with _BUILD:
            RECEIVED[self.key] = RECEIVED.get(self.key, 0) + 1

    def __dask_tokenize__(self):
        return ("vaplan.Shared", self.key)

    def value(self) -> Any:
        with _BUILD:
            if self.key in _VALUES:
                _VALUES.move_to_end(self.key)
                return _VALUES[self.key]
            v = self.payload if self.build is None else self.build(self.payload)
            _remember(self.key, v)
            return v


class Ref:
    """What a job carries instead of the shared data: its content key; the worker resolves it from
    the copy :func:`install` left in the process."""

    __slots__ = ("key",)

    def __init__(self, key: str):
        self.key = key

    def __getstate__(self):
        return self.key

    def __setstate__(self, key) -> None:
        self.key = key

    def value(self) -> Any:
        with _BUILD:
            if self.key in _VALUES:
                _VALUES.move_to_end(self.key)
                return _VALUES[self.key]
            shared = _PAYLOADS.get(self.key)
        if shared is None:  # pragma: no cover - the plugin reaches every worker before its jobs
            raise RuntimeError(f"shared data {self.key} is not installed on this worker")
        return shared.value()


def install(shared: Shared) -> None:
    """Keep ``shared`` in this process for the :class:`Ref` of its jobs."""
    with _BUILD:
        _PAYLOADS[shared.key] = shared


def uninstall(key: str) -> None:
    with _BUILD:
        _PAYLOADS.pop(key, None)


def received() -> dict[str, int]:
    """How many times each :class:`Shared` payload arrived in this process (``client.run(received)``
    asks every worker: once per worker per sweep is the design)."""
    with _BUILD:
        return dict(RECEIVED)


def cpu_seconds() -> float:
    """User + system CPU seconds of this process so far (all its threads); ``client.run`` it to
    account for the workers' CPU (load-independent overhead measurements)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _remember(key: str, value: Any) -> None:
    with _BUILD:
        _VALUES[key] = value
        _VALUES.move_to_end(key)
        while len(_VALUES) > _MAX_VALUES:
            _VALUES.popitem(last=False)


def task_shared(task) -> Shared:
    """A :class:`Shared` holding ``task`` for a sweep's jobs.

    A :class:`~vaplan.model.Task` pickles as its flat arrays (annotations included), and unpickles
    as an equal task whose nodes are built when asked and whose compiled form needs no Python pass
    over the nodes: for the 3,000-node task of the benchmarks ~0.03 s against ~0.3 s to validate
    its plain dict, and the worker's first compile ~0.01 s instead of ~0.5 s.

    Parameters
    ----------
    task : Task
        The task every job needs.

    Returns
    -------
    Shared
    """
    return Shared(task, value=task)
