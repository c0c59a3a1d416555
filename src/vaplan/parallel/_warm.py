"""Warm processes: the warm-up registry, numba's thread count per job, glibc's malloc thresholds.

A package whose jobs run compiled kernels registers a warm-up (:func:`register_warmup`): a
module-level function of no arguments that runs its kernels once on a tiny task, which loads them
from numba's on-disk cache (``cache=True``). :func:`warm_up` runs every registered warm-up not yet
run in this process. Workers run it before their first job (the :class:`~vaplan.parallel.WarmUp`
plugin carries the names the client registered; ``dask worker --preload`` runs
:func:`dask_setup`), so this module knows nothing of the packages that register.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager

__all__ = ["COMPUTE_THREADS", "register_warmup", "registered", "warm_up", "warmed", "dask_setup",
           "restore_malloc", "compute_threads"]

#: numba threads per job run under Dask (the Dask workers are the parallelism).
COMPUTE_THREADS = 1

_REGISTRY: dict[str, Callable[[], object]] = {}  # "module:qualname" -> warm-up, in registration order
_DONE: list[str] = []  # the warm-ups run in this process, in order
_LOCK = threading.RLock()  # one warm-up at a time (two threads must not compile the same kernel)


def _name(fn: Callable) -> str:
    return f"{fn.__module__}:{fn.__qualname__}"


def register_warmup(fn: Callable[[], object]) -> Callable[[], object]:
    """Register ``fn`` (module level, no arguments) to run once per process by :func:`warm_up`;
    returns ``fn`` (so it works as a decorator).

    Parameters
    ----------
    fn : callable
        Runs the caller's compiled kernels once on a tiny task.

    Returns
    -------
    callable
        ``fn``.

    Examples
    --------
    >>> from vaplan.parallel import register_warmup, registered
    >>> any(name.startswith("vaplan.planners") for name in registered())
    True
    """
    if "<" in fn.__qualname__:
        raise ValueError(f"a warm-up must be a module-level function, got {fn.__qualname__}")
    with _LOCK:
        _REGISTRY.setdefault(_name(fn), fn)
    return fn


def registered() -> tuple[str, ...]:
    """The names (``module:function``) of the warm-ups registered in this process."""
    with _LOCK:
        return tuple(_REGISTRY)


def import_warmups(names: Iterable[str]) -> None:
    """Register the warm-ups named ``module:function`` by importing their modules (a worker gets
    the client's names)."""
    for name in names:
        module, _, qualname = name.partition(":")
        fn = getattr(importlib.import_module(module), qualname)
        register_warmup(fn)


def warm_up() -> None:
    """Run every registered warm-up not yet run in this process (numba on
    :data:`COMPUTE_THREADS` threads, as each job runs, the kernels compiled), after
    :func:`restore_malloc`."""
    with _LOCK:
        todo = [(name, fn) for name, fn in _REGISTRY.items() if name not in _DONE]
        if not todo:
            return
        restore_malloc()
        from vaplan.engine import kernel_mode  # lazy: parallel imports nothing above errors

        # compiled: the warm-ups' tiny tasks would otherwise run the kernels as Python and load none
        with compute_threads(COMPUTE_THREADS), kernel_mode("compiled"):
            for name, fn in todo:
                fn()
                _DONE.append(name)


def warmed() -> list[str]:
    """The warm-ups run in this process so far (``client.run(warmed)`` asks every worker)."""
    with _LOCK:
        return list(_DONE)


def dask_setup(worker=None) -> None:
    """Dask preload hook: ``dask worker --preload vaplan.analysis --preload vaplan.parallel`` runs
    :func:`warm_up` while the worker starts, before it registers with the scheduler, over the
    warm-ups the earlier preloads registered (see docs/analysis.md).

    Parameters
    ----------
    worker : distributed.Worker or None, default None
        The starting worker (Dask passes it; unused).
    """
    warm_up()


#: glibc's mallopt parameters (malloc.h) and the values :func:`restore_malloc` sets: the largest
#: mmap threshold glibc's own dynamic rule reaches on 64-bit, and twice that as the trim threshold
#: (the same rule).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD = 32 << 20


def restore_malloc() -> bool:
    """Undo Dask's ``MALLOC_TRIM_THRESHOLD_`` in this process (glibc only); True if it was set.

    A Dask nanny starts its worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (to hand freed memory back
    to the OS at once). Setting it also turns off glibc's dynamic mmap threshold, so every array of
    more than 128 kB is a fresh ``mmap`` whose pages fault in again on first touch, and the Monte
    Carlo's per-batch draws cost far more CPU than in a plain process (measured in
    docs/analysis.md). This sets the thresholds glibc's dynamic rule would reach. Called by
    :func:`warm_up`, so by every worker vaplan warms, on any deployment."""
    import os
    import sys

    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD))


@contextmanager
def compute_threads(n: int | None) -> Iterator[None]:
    """numba's parallel kernels on ``n`` threads in this thread for the block (None: unchanged),
    restoring the previous setting afterwards."""
    if n is None:
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(before)
