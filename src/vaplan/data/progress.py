"""Progress display for long imports and fits: a rich bar on stderr, only when stderr is a TTY.

``progress`` arguments of the data API accept ``False`` (nothing), ``True`` (a bar of its own when
the work is long and stderr is a terminal) or a :class:`Stages` object shared by several steps.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["Stages", "stages", "LONG_ROWS"]

#: Work on fewer rows than this finishes in a blink: no bar.
LONG_ROWS = 50_000


class Stages:
    """One transient rich bar whose description names the current stage (``reading``, ``hashing``,
    ``inserting``...). ``total=None`` shows an indeterminate bar. Disabled: every call is a no-op."""

    def __init__(self, enabled: bool):
        self._p: Any = None  # a rich Progress when enabled
        self._task: Any = None  # its current task id
        if enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._p = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                console=Console(stderr=True), transient=True,
            )
            self._p.start()

    @property
    def enabled(self) -> bool:
        return self._p is not None

    def stage(self, description: str, total: int | None = None) -> None:
        if self._p is None:
            return
        if self._task is not None:  # a fresh task: rich's reset cannot go back to "no total"
            self._p.remove_task(self._task)
        self._task = self._p.add_task(description, total=total)
        self._p.refresh()

    def advance(self, k: int = 1) -> None:
        if self._p is not None and self._task is not None:
            self._p.update(self._task, advance=k)

    def close(self) -> None:
        if self._p is not None:
            self._p.stop()
            self._p = None

    def __enter__(self) -> Stages:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def stages(progress: bool | Stages, rows: int | None = None) -> tuple[Stages, bool]:
    """``(Stages, owned)`` for a ``progress`` argument; ``owned`` = the caller must close it.

    ``True`` gives a bar only on a TTY and (when ``rows`` is known) for at least :data:`LONG_ROWS`.
    """
    if isinstance(progress, Stages):
        return progress, False
    on = bool(progress) and sys.stderr.isatty() and (rows is None or rows >= LONG_ROWS)
    return Stages(on), True
