"""The word a first run owes its user: "compiling kernels (first run only)" on a terminal.

vaplan's compiled kernels are numba functions cached on disk (``cache=True``); a fresh environment
compiles them on first use, which takes seconds to tens of seconds. :func:`compile_notice` says so
the moment numba compiles one (a cache miss: numba's ``numba:compile`` event fires only then), once
per command. It never imports numba: a daemon thread waits for the command to have imported it, so a
command that does not use the kernels, or finds them all in the cache, prints nothing and pays
nothing but a sleeping thread, and only on a terminal.
"""

from __future__ import annotations

import contextlib
import sys
import threading

__all__ = ["compile_notice", "MESSAGE"]

MESSAGE = "compiling kernels (first run only; later runs load them from the cache) ..."
POLL_S = 0.05


def _loaded(name: str):
    """``sys.modules[name]`` once its import has finished (None before)."""
    mod = sys.modules.get(name)
    spec = getattr(mod, "__spec__", None)
    return mod if mod is not None and not getattr(spec, "_initializing", False) else None


@contextlib.contextmanager
def compile_notice(stream=None, *, enabled: bool | None = None):
    """Within the block, print :data:`MESSAGE` on ``stream`` (stderr) when numba first compiles.

    Parameters
    ----------
    stream : file or None, default None
        Where to print (``sys.stderr``).
    enabled : bool or None, default None
        Watch at all; default: when ``stream`` is a terminal.
    """
    stream = sys.stderr if stream is None else stream
    if enabled is None:
        enabled = bool(getattr(stream, "isatty", lambda: False)())
    if not enabled:
        yield
        return
    done = threading.Event()
    said = threading.Event()
    installed: list = []

    def say() -> None:
        if not said.is_set():
            said.set()
            print(MESSAGE, file=stream, flush=True)

    def watch() -> None:
        while not done.wait(POLL_S):
            event = _loaded("numba.core.event")
            if event is None or _loaded("numba") is None:
                continue

            listener = type("Notice", (event.Listener,), {"on_start": lambda self, ev: say(),
                                                           "on_end": lambda self, ev: None})()
            event.register("numba:compile", listener)
            installed.append((event, listener))
            return

    thread = threading.Thread(target=watch, name="vaplan-compile-notice", daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join(1.0)
        for event, listener in installed:
            event.unregister("numba:compile", listener)
