"""What every backend shares: the column order of a bulk insert and identifier quoting."""

from __future__ import annotations

from collections.abc import Sequence

from vaplan.data.schema import COLUMNS

#: Columns of a bulk insert into ``events``, in order.
NAMES = ("row_hash", "import_id", *COLUMNS)
#: The ``events`` columns that may be NULL.
NULLABLE = frozenset({"level", "features"})


def quote(names: Sequence[str]) -> str:
    """``"a", "b"``: double-quoted identifiers (our own column names, never user text)."""
    return ", ".join(f'"{c}"' for c in names)
