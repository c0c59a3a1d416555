"""The console's server-side state (:class:`Console`, shared by every request and tab) and the demo.

The routers (:mod:`vaplan.web.routers`) reach it as ``request.app.state.console``.
"""

from __future__ import annotations

import math
import os
import threading
from importlib import resources
from pathlib import Path
from typing import Any

from vaplan.errors import InputError
from vaplan.model import Task
from vaplan.web import dataview, planview
from vaplan.web._http import NotFound
from vaplan.web.hub import Hub
from vaplan.web.run_controller import RunController

__all__ = ["Console", "demo_tasks", "seed_demo_store", "recorder_for", "file_labels"]


class Console:
    """The server-side state shared by every request and tab."""

    def __init__(self, *, token: str | None, max_upload: int, store: str | None, demo: bool,
                 run: RunController, hub: Hub, max_tasks: int = 50, max_concurrent_uploads: int = 4,
                 parse_timeout: float = 10.0) -> None:
        self.token = token
        self.max_upload = max_upload
        self.store_url = store
        self.demo = demo
        self.cell: str | None = None
        self.run = run
        self.hub = hub
        self.max_tasks = max_tasks
        self.tasks: dict[str, planview.TaskEntry] = {}
        self.max_concurrent_uploads = max_concurrent_uploads
        #: Seconds an upload may take to parse and validate before the client gets a 422.
        self.parse_timeout = parse_timeout
        #: An upload's body must arrive within this many seconds plus its size at
        #: :attr:`min_upload_rate` bytes/s (else 408): slow clients hold no parse slot, and not for long.
        self.upload_grace = 10.0
        self.min_upload_rate = 32 * 1024
        #: Uploads parse in worker threads: a few at a time, the rest get 429.
        self.upload_slots = threading.BoundedSemaphore(max_concurrent_uploads)
        self._store = None
        self._store_lock = threading.Lock()
        self._lock = threading.Lock()

    def add_task(self, task: Task, *, origin: str, warnings_: tuple[str, ...] = ()) -> planview.TaskEntry:
        """Load ``task``; its ``origin`` label (``file: ...``, ``upload: ...``) is made unique among the
        loaded tasks (`` (2)``, ...), so the task selectors never show two identical entries."""
        with self._lock:
            taken = {e.origin for e in self.tasks.values()}
            label, n = origin, 2
            while label in taken:
                label, n = f"{origin} ({n})", n + 1
        entry = planview.TaskEntry(task, origin=label, warnings_=warnings_)
        with self._lock:
            if len(self.tasks) >= self.max_tasks:  # forget the oldest upload
                oldest = next((k for k, e in self.tasks.items() if e.origin.startswith("upload")), None)
                if oldest is None:
                    raise InputError(f"at most {self.max_tasks} tasks may be loaded", place="upload")
                del self.tasks[oldest]
            self.tasks[entry.id] = entry
        return entry

    def entry(self, task_id: str) -> planview.TaskEntry:
        e = self.tasks.get(task_id)
        if e is None:
            raise NotFound(f"no task {task_id!r} is loaded")
        return e

    def store(self):
        if self.store_url is None:
            raise NotFound("no trial store: start the console with --store S (or --demo)")
        with self._store_lock:
            if self._store is None:
                from vaplan.data import open_store

                self._store = open_store(self.store_url)
            return self._store

    def info(self) -> dict[str, Any]:
        from vaplan import __version__

        return {"version": __version__, "demo": self.demo, "tasks": [e.summary() for e in self.tasks.values()],
                "store": self.store_url is not None, "run_available": self.run.modules_factory is not None,
                "max_upload": self.max_upload, "token": self.token is not None,
                "filters": list(dataview.FILTER_KEYS), "group_keys": list(dataview.GROUP_KEYS),
                "cell": self.cell}

    # -- planning (run in a worker thread by the routers) ---------------------------------------
    @staticmethod
    def evaluate(entry: planview.TaskEntry, changes: Any, *, want_optimum: bool | None = None,
                 need_task: bool = True):
        """``(checked changes, task, ladder, optimum)`` of ``entry`` under what-if ``changes``."""
        checked = planview.check_changes(entry.task, changes)
        task, ladder, opt = entry.evaluate(checked, want_optimum=want_optimum, need_task=need_task)
        # the costs must still add up in floating point (E = +inf of a plan that never finishes,
        # on a task with loops, is an answer, not an overflow)
        added = sum(v for k, v in checked.items() if not k.endswith(".p"))
        if checked and not math.isfinite(entry.task.total_cost + added):
            raise InputError("these values make the expected cost overflow to infinity "
                             "(costs too large to add up in floating point)", place="changes")
        return checked, task, ladder, opt

    def plan_of(self, entry: planview.TaskEntry, changes: Any, *, want_optimum: bool | None = None) -> dict[str, Any]:
        """The Plan page's view of ``entry`` under ``changes``."""
        # the level table needs only the structure: the base task (no with_values per slider move)
        checked, task, ladder, opt = self.evaluate(entry, changes, want_optimum=want_optimum, need_task=False)
        return planview.plan_view(task, ladder, opt, entry_id=entry.id, changes=checked)


def file_labels(paths) -> list[str]:
    """The shortest trailing part of each path that tells it apart from the other (different) paths:
    ``disinfection.yaml``, or ``examples/disinfection.yaml`` beside ``copy/disinfection.yaml``.

    >>> file_labels(["/a/x.yaml", "/b/x.yaml", "/b/y.yaml"])
    ['a/x.yaml', 'b/x.yaml', 'y.yaml']
    """
    parts = [Path(os.path.abspath(os.fspath(p))).parts for p in paths]
    out = []
    for mine in parts:
        others = [p for p in parts if p != mine]
        k = 1
        while k < len(mine) and any(p[-k:] == mine[-k:] for p in others):
            k += 1
        out.append("/".join(mine[-k:]))
    return out


def demo_tasks() -> list[Path]:
    """The bundled example tasks the demo opens."""
    base = Path(str(resources.files("vaplan") / "examples"))
    names = ("bin_picking_uncluttered.yaml", "disinfection.yaml", "pick_and_place_vap.yaml",
             "bin_picking_cluttered.yaml", "disinfection_low_performer.yaml")
    return [base / n for n in names if (base / n).exists()]


def seed_demo_store(url: str, task: Task) -> None:
    """Fill an empty demo store with synthetic trials: three sessions (``trial_index`` 1-3, as the
    thesis' Table 6.3 columns) of three operators running every ladder level."""
    import pyarrow as pa

    import vaplan
    from vaplan.data import open_store, synth

    st = open_store(url)
    try:
        if st.count() == 0:
            n_levels = len(vaplan.levels(task).levels)
            for k in (1, 2, 3):
                table = synth(task, trials=24 * n_levels, operators=3, seed=7 + k, levels="all",
                              skill_sd=0.15, trial_prefix=f"demo-t{k}-")
                table = table.set_column(table.schema.get_field_index("trial_index"), "trial_index",
                                         pa.array([k] * table.num_rows, pa.int64()))
                st.add_events(table.to_pylist(), task=task, source=f"demo session {k}")
    finally:
        st.close()


def recorder_for(url: str | None):
    """The Run page's recorder: a crash-safe journal forwarding to the trial store at ``url``
    (SQLite or PostgreSQL, :func:`vaplan.runtime.open_recorder`)."""
    if url is None:
        return None
    from vaplan.runtime import open_recorder

    return open_recorder(url)
