"""Per-database backends of the trial store (:class:`vaplan.data.TrialStore`).

A backend knows how to open an engine for its URLs, how to bulk-insert a chunk of validated rows
(a *loader*: ``load(chunk, hashes, lo) -> added`` then ``finish() -> added``) and how to read
events back as a pyarrow table; ``errors`` are the DBAPI exception classes its raw-connection
paths raise (turned into one-line errors by the store).

- :mod:`~vaplan.data.backends.sqlite`: ``INSERT OR IGNORE`` through the raw sqlite3 connection,
  column-wise ``group_concat`` reads; WAL and pragmas on every connection.
- :mod:`~vaplan.data.backends.postgresql`: ``COPY`` into a staging table, ``INSERT ... ON
  CONFLICT DO NOTHING``; reads by ``COPY ... TO STDOUT`` parsed by pyarrow.
- :class:`CoreBackend`: any other SQLAlchemy database, row by row through Core (slow, portable).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vaplan.data.schema import COLUMNS, arrow_schema
from vaplan.errors import require

__all__ = ["Backend", "CoreBackend", "backend_for"]


class Backend:
    """The interface (and the portable defaults) of a store backend."""

    #: SQLAlchemy dialect name.
    dialect = "generic"
    #: DBAPI error classes raised by the raw-connection paths.
    errors: tuple[type[BaseException], ...] = ()

    def create_engine(self, sa, url: str, *, create: bool, busy_timeout: float = 60.0):
        """An SQLAlchemy engine for ``url`` (``busy_timeout``: seconds to wait for another writer)."""
        return sa.create_engine(url)

    def damage(self, exc: BaseException) -> Exception | None:
        """The one-line error for ``exc`` when it says the database is damaged (else ``None``)."""
        return None

    def ready(self, engine) -> None:
        """Called once the database is known to be a trial store (or new), before the store writes."""

    def loader(self, conn, import_id: int, store) -> Any:
        """A bulk loader writing into ``events`` inside the transaction of ``conn``."""
        return _CoreLoader(conn, import_id, store)

    def read(self, conn, store, items: list[tuple[str, list]], columns: Sequence[str],
             where: Mapping[str, Any] | None):
        """Events (``columns``, insertion order) matching ``items`` as a pyarrow table."""
        pa = require("pyarrow", "data")
        sa = store._sa
        schema = arrow_schema()
        stmt = sa.select(*[store.t_events.c[c] for c in columns]).where(*store._where(where)).order_by(store.t_events.c.id)
        data = conn.execute(stmt).fetchall()
        tr: list[Sequence[Any]] = list(zip(*data, strict=True)) if data else [[] for _ in columns]
        return pa.table({c: pa.array(v, schema.field(c).type) for c, v in zip(columns, tr, strict=True)})


class CoreBackend(Backend):
    """Any other SQLAlchemy backend (the :class:`Backend` defaults)."""


def backend_for(url: str) -> Backend:
    """The backend of an SQLAlchemy URL (by its dialect prefix)."""
    if url.startswith("sqlite"):
        from vaplan.data.backends.sqlite import SqliteBackend

        return SqliteBackend()
    if url.startswith("postgresql"):
        from vaplan.data.backends.postgresql import PostgresBackend

        return PostgresBackend()
    return CoreBackend()


class _CoreLoader:
    """Any other SQLAlchemy backend: row by row through Core, a savepoint per row (slow, portable)."""

    def __init__(self, conn, import_id: int, store: Any):
        self.conn, self.import_id, self.store = conn, import_id, store

    def load(self, chunk, hashes: np.ndarray, lo: int) -> int:
        count = 0
        cols = [chunk.column(c).to_pylist() for c in COLUMNS]
        for h, *vals in zip(hashes, *cols, strict=True):
            row = {"row_hash": h.tobytes(), "import_id": self.import_id, **dict(zip(COLUMNS, vals, strict=True))}
            try:
                with self.conn.begin_nested():
                    self.conn.execute(self.store.t_events.insert().values(row))
                count += 1
            except self.store._sa.exc.IntegrityError:
                pass
        return count

    def finish(self) -> int:
        return 0
