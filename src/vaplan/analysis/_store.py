"""Reading trial data for the analysis tools: a store URL/path, an open store or an event table."""

from __future__ import annotations

import os
from collections.abc import Mapping

from vaplan.errors import InputError, require

__all__ = ["events_of", "operator_fits"]


def events_of(source, *, where: Mapping | None = None, task=None):
    """The event table of ``source``: a :class:`pyarrow.Table` (returned as is), an open
    :class:`vaplan.data.TrialStore`, or a store path / URL (opened read-only, closed afterwards).
    From a store, ``task`` keeps only that task's trials (and those of unknown task)."""
    pa = require("pyarrow", "data")
    if isinstance(source, pa.Table):
        return source
    if hasattr(source, "events"):
        return source.events(where=where, task=task)
    from vaplan.data import open_store

    text = os.fspath(source)
    if "://" not in text and not os.path.exists(text):
        raise InputError("no such trial store", source=text)
    store = open_store(text, create=False)
    try:
        return store.events(where=where, task=task)
    finally:
        store.close()


def operator_fits(task, source, *, n_boot: int = 200, seed: int = 0) -> dict:
    """Per-operator fits (:func:`vaplan.data.fit_groups` by ``operator``), without the ``all`` group.

    Returns ``{operator name: FitResult}`` (operator names as in the store; empty-operator rows, the
    robot's own data, belong to every operator)."""
    from vaplan.data import fit_groups

    table = events_of(source, task=task)
    if table.num_rows == 0:
        return {}
    groups = fit_groups(task, table, by=["operator"], warn=False, n_boot=n_boot, seed=seed)
    groups.pop("all", None)
    names = {}
    ops = sorted({o for o in table.column("operator").to_pylist() if o})
    from vaplan.data.fit import group_file_name

    for op in ops:
        key = group_file_name({"operator": op})
        key = "all_" if key == "all" else key
        if key in groups:
            names[op] = groups[key]
    return names
