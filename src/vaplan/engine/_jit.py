"""Engine kernels: plain Python functions that Numba compiles on first use, run as Python on small tasks.

A kernel is written once, as a Python function over NumPy arrays in the subset of Python Numba
compiles (loops, scalar arithmetic, ``np.empty``...). :func:`kernel` wraps it in a :class:`Kernel`:

- ``mode "auto"`` (the default): a call whose work (the elements of its array arguments, or what
  the kernel's ``work`` function says) is below :data:`SMALL_WORK` runs the function as plain Python
  while the compiled version is not loaded yet, so a small task never imports Numba; a bigger call
  compiles it (or loads it from Numba's on-disk cache) and from then on every call runs compiled.
  Once the process has spent :data:`PYTHON_BUDGET` CPU seconds in kernels run as Python (many small
  calls: a sweep over samples, an online planner), loading them compiled has paid for itself, and
  every kernel runs compiled from then on.
- ``"python"``: always plain Python; ``"compiled"``: always compiled (what the warm-up uses, so it
  loads every kernel signature).

Both run the same operations in the same order on IEEE doubles (Numba contracts no multiply-add
without ``fastmath``; the engine's kernels use their own dense solver, not LAPACK), so the results
are bit for bit the same (``tests/engine/test_kernel_modes.py`` checks it on random tasks). Calls
between kernels stay in the caller's mode: compiled kernels call compiled ones; a kernel running as
Python calls the others as Python. Python-mode arithmetic is silent like the compiled one
(``np.errstate(all="ignore")``).
"""

from __future__ import annotations

import os
import threading
import time
import types
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

__all__ = ["Kernel", "kernel", "prange", "kernel_mode", "prefer_compiled", "array_work", "SMALL_WORK", "PYTHON_BUDGET", "MODES"]

#: A kernel call on fewer array elements than this runs as Python until the kernel is compiled:
#: below it, plain Python finishes before Numba would have loaded (importing Numba and loading a
#: kernel from its cache cost ~0.3-0.5 s on a quiet machine; docs/planners.md, "Start-up").
SMALL_WORK = 4000

#: CPU seconds spent in kernels run as Python after which ``auto`` runs every kernel compiled: about
#: what importing Numba and loading the kernels from its cache costs, so a process never spends more
#: than twice what the better choice would have (the ski-rental rule).
PYTHON_BUDGET = 0.5

MODES = ("auto", "python", "compiled")

#: ``range`` in Python mode; compiled kernels get ``numba.prange`` in its place.
prange = range

_JIT_DEFAULTS = {"cache": True, "nogil": True, "boundscheck": False}
_local = threading.local()
_lock = threading.RLock()
_spent = [0.0]  # seconds in kernels run as Python, this process
_mode = os.environ.get("VAPLAN_KERNELS", "auto")
if _mode not in MODES:  # pragma: no cover - a bad environment setting
    _mode = "auto"


def array_work(args: tuple) -> int:
    """The elements of the array arguments (and of arrays inside tuple arguments, e.g. KernelArrays)."""
    w = 0
    for a in args:
        if isinstance(a, np.ndarray):
            w += a.size
        elif isinstance(a, tuple):
            for b in a:
                if isinstance(b, np.ndarray):
                    w += b.size
    return w


class Kernel:
    """A kernel function: call it like the function; :attr:`py` is the plain function and
    :meth:`compiled` the Numba dispatcher (compiled on first use)."""

    def __init__(self, fn: Callable, opts: dict, work: Callable[[tuple], float] | None):
        self.py = fn
        self.opts = opts
        self.work = work or array_work
        self._jit: Any = None
        self.__name__ = fn.__name__
        self.__qualname__ = fn.__qualname__
        self.__module__ = fn.__module__
        self.__doc__ = fn.__doc__
        self.__wrapped__ = fn

    def __repr__(self) -> str:
        return f"<kernel {self.__module__}.{self.__qualname__}>"

    @property
    def is_compiled(self) -> bool:
        """Whether the compiled version is loaded in this process."""
        return self._jit is not None

    def compiled(self) -> Any:
        """The Numba dispatcher (created on first use; it compiles, or loads from the on-disk cache,
        per argument types when first called)."""
        jit = self._jit
        if jit is not None:
            return jit
        with _lock:
            if self._jit is None:
                import numba

                fn = self.py
                names = fn.__code__.co_names
                g = dict(fn.__globals__)
                for name in names:
                    dep = g.get(name)
                    if isinstance(dep, Kernel) and dep is not self:
                        g[name] = dep.compiled()
                    elif isinstance(dep, types.ModuleType):  # kernels reached as module.attribute
                        used = [a for a in names if isinstance(getattr(dep, a, None), Kernel)]
                        if used:
                            proxy = types.ModuleType(dep.__name__)
                            proxy.__dict__.update(dep.__dict__)
                            for a in used:
                                setattr(proxy, a, getattr(dep, a).compiled())
                            g[name] = proxy
                g["prange"] = numba.prange
                clone = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
                clone.__qualname__ = fn.__qualname__
                clone.__module__ = fn.__module__
                clone.__doc__ = fn.__doc__
                self._jit = numba.njit(**self.opts)(clone)
        return self._jit

    def __call__(self, *args):
        if getattr(_local, "python", False):
            return self.py(*args)
        jit = self._jit
        mode = _mode
        if mode == "compiled" or (mode == "auto" and (jit is not None or _spent[0] > PYTHON_BUDGET
                                                      or self.work(args) >= SMALL_WORK)):
            return (jit or self.compiled())(*args)
        _local.python = True
        t0 = time.thread_time()
        try:
            with np.errstate(all="ignore"):
                return self.py(*args)
        finally:
            _local.python = False
            _spent[0] += time.thread_time() - t0


def kernel(fn: Callable | None = None, *, work: Callable[[tuple], float] | None = None, **opts) -> Any:
    """Make ``fn`` an engine kernel (a :class:`Kernel`); ``opts`` go to ``numba.njit`` (defaults:
    ``cache=True, nogil=True, boundscheck=False``); ``work(args)`` estimates a call's size (default:
    the elements of its array arguments), compared with :data:`SMALL_WORK`."""
    options = {**_JIT_DEFAULTS, **opts}

    def wrap(f: Callable) -> Kernel:
        return Kernel(f, options, work)

    return wrap if fn is None else wrap(fn)


def prefer_compiled(namespace) -> None:
    """In ``auto`` mode, run the kernels of ``namespace`` (a module, e.g. :mod:`vaplan.engine.kernels`)
    compiled from now on, whatever a call's size: for an object that calls them many times on one
    task (an online planner), where loading them once costs less than running every call as Python.
    Creating the dispatchers compiles nothing yet; each loads from Numba's cache on its first call."""
    for obj in list(vars(namespace).values()):
        if isinstance(obj, Kernel):
            obj.compiled()


@contextmanager
def kernel_mode(mode: str) -> Iterator[None]:
    """Run the engine's kernels in ``mode`` inside the block, in every thread.

    A process-wide setting; the environment variable ``VAPLAN_KERNELS`` sets the default. Results
    are the same in every mode, only the speed differs.

    Parameters
    ----------
    mode : {"auto", "python", "compiled"}
        ``auto`` runs small calls as Python until a kernel is compiled; ``python`` never loads Numba;
        ``compiled`` compiles every kernel a call reaches (or loads it from Numba's cache).

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.engine import kernel_mode
    >>> from vaplan.testing import toy_task
    >>> with kernel_mode("python"):
    ...     round(vaplan.expected_cost(toy_task(), ["locate"]).expected_cost, 3)
    9.628
    """
    global _mode
    if mode not in MODES:
        raise ValueError(f"unknown kernel mode {mode!r}; choose from {', '.join(map(repr, MODES))}")
    with _lock:
        before, _mode = _mode, mode
    try:
        yield
    finally:
        _mode = before
