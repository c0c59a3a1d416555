"""Loading a task file for a command: what ``vaplan check`` refuses, every command refuses.

A file with a loop that no plan leaves (no goal and no abort reachable) would make every plan
"never finish": no command plans, prices, exports or runs it; each gives the error ``check`` gives.
"""

from __future__ import annotations

__all__ = ["load_task_file"]


def load_task_file(path: str):
    """The :class:`~vaplan.model.Task` in ``path``, refused (one line, exit 2) as ``vaplan check``
    refuses it."""
    from vaplan.model import load_task, refuse_never_ending_loops

    task = load_task(path)
    refuse_never_ending_loops(task, source=path)
    return task
