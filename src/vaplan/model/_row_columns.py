"""The columns of a trial-log row (thesis sections 5.2 and 6.2: what is logged).

One row is one module execution (or a recovery or hold row, :mod:`vaplan.model._row_modes`). The
CSV column names are exactly these, in this order; ``level``, ``plan`` and ``features`` may be
left out. The runtime writes these rows and the trial store reads them, so the names live here,
below both (:data:`vaplan.data.schema.COLUMNS` and :data:`vaplan.runtime.EVENT_COLUMNS` are these).
"""

from __future__ import annotations

__all__ = ["ROW_REQUIRED", "ROW_OPTIONAL", "ROW_COLUMNS"]

#: The columns every trial log has.
ROW_REQUIRED: tuple[str, ...] = (
    "trial_id", "operator", "condition", "trial_index", "node", "subtask", "mode",
    "start", "end", "result", "next_node",
)
#: The columns a trial log may leave out.
ROW_OPTIONAL: tuple[str, ...] = ("level", "plan", "features")
#: Every column of a trial-log row, in order.
ROW_COLUMNS: tuple[str, ...] = ROW_REQUIRED + ROW_OPTIONAL
