"""Worker processes that never outlive the process that started them.

:func:`die_with_parent` is a ``ProcessPoolExecutor`` initializer: on Linux the kernel sends the worker
``SIGKILL`` the moment its parent exits (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread also
checks the parent's pid twice a second and ends the worker when it changes (the worker was
re-parented: its parent died, even by ``kill -9``). Without this a killed ``vaplan simulate
--workers N`` would leave N orphans computing for nobody.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid`` is no longer its parent (see the module docstring)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no prctl: the thread below still works
            pass
    if os.getppid() != parent_pid:  # the parent died before the prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="vaplan-parent-watch", daemon=True).start()
