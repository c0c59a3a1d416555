"""Trial data: the event schema, the trial store, log import/export, fitting, compare, synth.

Python API (for the runtime executive and anything else that records trials)::

    from vaplan.data import open_store, Event

    store = open_store("trials.db")                 # SQLite file (WAL); or "sqlite:///trials.db",
                                                    # "postgresql://user@host:5432/db" (psycopg 3)
    # one trial, committed as a unit when the block exits normally:
    with store.trial("run-17", operator="ana", condition="clutter", trial_index=2,
                     level=3, plan=["P1", "P3"], task=task) as t:
        t.record(node="n1", subtask="P1", mode="autonomous", start=0.0, end=2.8,
                 result="success", next_node="n2", features={"depth": 0.41})
    # or any iterable of Event / row dicts, in one transaction:
    summary = store.add_events([Event(trial_id="run-18", node="n1", mode="manual", start=0, end=3,
                                      result="fault")], task=task)
    summary.added, summary.rejected, summary.rejects   # ImportSummary (frozen)
    table = store.events(where={"operator": "ana"})     # pyarrow.Table, columns = schema.COLUMNS
    store.count(), store.rejects(), store.imports()
    store.close()

``task`` (a :class:`vaplan.model.Task`, optional) checks nodes, subtasks, modes and successors
against the skeleton; invalid events are never inserted but kept in the store's rejects table.
Events with the same content are stored once (content hash), so re-sending is harmless.

Files: :func:`import_file` (CSV, JSON Lines, Parquet, ROS 2 bags), :func:`write_events`
(CSV/Parquet/JSONL), :func:`write_rosbag`. Fitting: :func:`fit` / :func:`fit_groups` (thesis
sections 5.2, 6.2), :func:`compare` (Tables 6.3/6.4), :func:`synth` (synthetic trials).
Long imports and fits show a rich progress bar on a terminal (:mod:`vaplan.data.progress`).
See docs/trials.md for the schema, the counting rules and a worked example.
"""

from __future__ import annotations

from vaplan.data.compare import CompareResult, compare
from vaplan.data.fit import FitResult, ModeFit, fit, fit_groups
from vaplan.data.io import import_file, read_events, write_events, write_rosbag  # noqa: I001
from vaplan.data.schema import (
    COLUMNS,
    HOLD,
    MODES,
    OPTIONAL,
    RECOVERY,
    REQUIRED,
    RESULTS,
    Event,
    Reject,
    normalize,
)
from vaplan.data.store import (
    WHERE_KEYS,
    ImportSummary,
    TrialRecorder,
    TrialStore,
    open_store,
    store_url,
)
from vaplan.data.synth import synth

__all__ = [
    "COLUMNS", "REQUIRED", "OPTIONAL", "MODES", "RESULTS", "RECOVERY", "HOLD", "WHERE_KEYS",
    "Event", "Reject", "normalize",
    "TrialStore", "TrialRecorder", "ImportSummary", "open_store", "store_url",
    "import_file", "read_events", "write_events", "write_rosbag",
    "fit", "fit_groups", "FitResult", "ModeFit",
    "compare", "CompareResult",
    "synth",
]

