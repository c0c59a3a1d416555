"""The SQLite backend of the trial store: WAL, bulk ``INSERT OR IGNORE``, column-wise reads.

Inserts go through the raw ``sqlite3`` connection (``executemany`` over column lists; the unique
``row_hash`` index does the dedup); each text column is read as one ``group_concat`` blob split by
lengths into a pyarrow array.
"""

from __future__ import annotations

import itertools
import os
import sqlite3
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vaplan._files import check_regular
from vaplan.data.backends import Backend
from vaplan.data.backends._common import NAMES as _NAMES
from vaplan.data.backends._common import NULLABLE as _NULLABLE
from vaplan.data.backends._common import quote as _q
from vaplan.data.schema import COLUMNS, arrow_schema
from vaplan.errors import InputError, require

__all__ = ["SqliteBackend"]

_SQLITE_CACHE_KIB = 128 * 1024  # page cache per connection (allocated as used)
_READ_WINDOW = 1_000_000  # ids per SQLite read query (bounds the size of one group_concat blob)


class SqliteBackend(Backend):
    """SQLite files (WAL: readers never block the writer) and ``sqlite://`` (in memory)."""

    dialect = "sqlite"
    errors = (sqlite3.DatabaseError,)

    def __init__(self) -> None:
        self._ready: dict[int, bool] = {}  # engine id -> checked (WAL from then on)
        self._path = ""

    def create_engine(self, sa, url: str, *, create: bool, busy_timeout: float = 60.0):
        path = url.split("sqlite:///", 1)[1] if "sqlite:///" in url else ""
        self._path = path or url
        if path and not create and not os.path.exists(path):
            raise InputError("no such trial store", source=path)
        if path and os.path.exists(path):
            check_regular(path)  # not a directory, device or FIFO (nor a link to one)
        if path and os.path.dirname(path) and not os.path.isdir(os.path.dirname(path)):
            raise InputError("directory does not exist", source=path)
        # a concurrent writer (another import) holds the lock: wait for it up to busy_timeout seconds
        engine = sa.create_engine(url, connect_args={"timeout": float(busy_timeout)})

        @sa.event.listens_for(engine, "handle_error")
        def _damaged(ctx):  # a damaged file is one line naming it, wherever the store reads it
            if _is_damage(ctx.original_exception):
                raise damaged(path or url, ctx.original_exception) from None

        @sa.event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _rec):
            cur = dbapi_conn.cursor()
            if path and self._ready.get(id(engine)):  # a file not yet checked is not changed
                cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute(f"PRAGMA cache_size=-{_SQLITE_CACHE_KIB}")  # the row-hash index stays in memory
            cur.execute("PRAGMA temp_store=MEMORY")
            cur.close()

        return engine

    def damage(self, exc: BaseException) -> Exception | None:
        return damaged(self._path, exc) if _is_damage(exc) else None

    def ready(self, engine) -> None:
        """The file is a trial store (or new): switch it to WAL, on every connection from now."""
        self._ready[id(engine)] = True
        engine.dispose()  # connections opened for the checks were not in WAL mode

    def loader(self, conn, import_id: int, store) -> Any:
        return _SqliteLoader(conn, import_id)

    def read(self, conn, store, items: list[tuple[str, list]], columns: Sequence[str],
             where: Mapping[str, Any] | None):
        try:
            return _read_sqlite(conn.connection.dbapi_connection, items, columns)
        except sqlite3.DatabaseError as exc:
            if _is_damage(exc):
                raise damaged(store.url.split("sqlite:///", 1)[-1], exc) from None
            raise


def _is_damage(exc: BaseException) -> bool:
    """Whether SQLite says its file is damaged or not a database (``SQLITE_CORRUPT``,
    ``SQLITE_NOTADB``: the plain ``DatabaseError``, not one of its subclasses)."""
    return type(exc) is sqlite3.DatabaseError


def damaged(path: str, exc: BaseException) -> InputError:
    """The one-line error of a damaged SQLite store (the store is left as it is)."""
    return InputError(f"the trial store is damaged ({str(exc).strip()}); it was left as it is: restore it from a "
                      "backup, or recover what is readable with sqlite3's .recover", source=path)


class _SqliteLoader:
    """``INSERT OR IGNORE`` through the raw sqlite3 connection: the unique ``row_hash`` index
    drops rows already stored (or repeated within the file); ``rowcount`` counts the added ones."""

    def __init__(self, conn, import_id: int):
        self.raw = conn.connection.dbapi_connection
        self.import_id = int(import_id)
        # import_id is a literal (an int we made): one parameter less per row
        self.sql = f"INSERT OR IGNORE INTO events ({_q(_NAMES)}) VALUES (?, {self.import_id:d}, {', '.join('?' * len(COLUMNS))})"

    def load(self, chunk, hashes: np.ndarray, lo: int) -> int:
        hb = hashes.tobytes()
        keys = [hb[i : i + 16] for i in range(0, len(hb), 16)]
        cols = [chunk.column(c).to_pylist() for c in COLUMNS]
        cur = self.raw.cursor()
        try:
            cur.executemany(self.sql, zip(keys, *cols, strict=True))
            return max(cur.rowcount, 0)
        finally:
            cur.close()

    def finish(self) -> int:
        return 0




def _split_ints(text: str | None, n: int):
    """A pyarrow int64 array from comma-separated decimals (empty entries are nulls)."""
    pa = require("pyarrow", "data")
    pc = require("pyarrow.compute", "data")
    if n == 0 or text is None:
        return pa.array([], pa.int64())
    parts = pc.split_pattern(pa.array([text], pa.large_string()), ",").flatten()
    if len(parts) != n:  # pragma: no cover - SQLite skipped a value: never with coalesce()
        raise RuntimeError(f"read {len(parts)} values for {n} rows")
    parts = pc.if_else(pc.equal(parts, ""), pa.scalar(None, pa.large_string()), parts)
    return pc.cast(parts, pa.int64())


def _split_text(data: bytes | None, m: int):
    """``m`` values joined by char(31) -> a large_string array, or None if a value holds char(31)."""
    pa = require("pyarrow", "data")
    buf = np.frombuffer(data or b"", dtype=np.uint8)
    sep = buf == 0x1F
    pos = np.flatnonzero(sep)
    if len(pos) != m - 1:
        return None
    off = np.empty(m + 1, dtype=np.int64)
    off[0], off[-1] = 0, len(buf) - len(pos)
    off[1:-1] = pos - np.arange(len(pos))
    return pa.LargeStringArray.from_buffers(m, pa.py_buffer(off), pa.py_buffer(buf[~sep] if len(pos) else buf))


def _read_sqlite(raw, items: list[tuple[str, list]], columns: Sequence[str]):
    """Events from SQLite, column-wise, without a Python object per text value: per text column one
    ``group_concat`` of the values joined by char(31), split by pyarrow (when a value contains
    char(31), the byte lengths are fetched and the array built from offsets); integers as decimal
    lists; floats through the cursor (SQLite's float-to-text would round them). All aggregates of a
    window come from one scan, so they agree on the row order; ``id`` says what it is."""
    pa = require("pyarrow", "data")
    pc = require("pyarrow.compute", "data")
    schema = arrow_schema()
    clauses, params = [], []
    for k, vals in items:
        clauses.append(f'"{k}" IN ({", ".join("?" * len(vals))})')
        params.extend(vals)
    text = [c for c in columns if pa.types.is_string(schema.field(c).type)]
    ints = [c for c in columns if pa.types.is_integer(schema.field(c).type)]
    floats = [c for c in columns if pa.types.is_floating(schema.field(c).type)]
    nullable = {c for c in text if c in _NULLABLE}
    sel = ["count(*)", "group_concat(id)"]
    for c in text:  # values joined by the unit separator (split below; lengths if a value holds one)
        sel.append(f"CAST(group_concat(coalesce(\"{c}\", ''), '\x1f') AS BLOB)")  # a literal: char(31) costs 2x
        if c in nullable:
            sel.append(f"group_concat(iif(\"{c}\" IS NULL, '1', '0'), '')")
    sel += [f"group_concat(coalesce(\"{c}\", ''))" for c in ints]
    cur = raw.cursor()
    try:
        lo_id, hi_id = cur.execute("SELECT min(id), max(id) FROM events").fetchone()
        parts = []
        if lo_id is not None:
            for w in range(lo_id - 1, hi_id, _READ_WINDOW):
                cond = " AND ".join(["id > ? AND id <= ?", *clauses])
                wp = [w, w + _READ_WINDOW, *params]
                row = cur.execute(f"SELECT {', '.join(sel)} FROM events WHERE {cond}", wp).fetchone()
                m = int(row[0])
                if m == 0:
                    continue
                ids = np.asarray(_split_ints(row[1], m))
                out: dict[str, Any] = {}
                at = 2  # the next column of row
                for c in text:
                    data = row[at]
                    at += 1
                    isnull = None
                    if c in nullable:
                        isnull = np.frombuffer(row[at].encode("ascii"), dtype=np.uint8) == ord("1")
                        at += 1
                    arr = _split_text(data, m)
                    if arr is None:  # some value contains char(31): fetch the byte lengths instead
                        v = f"coalesce(\"{c}\", '')"
                        data, lens = cur.execute(
                            f"SELECT CAST(group_concat({v}, '') AS BLOB), group_concat(length(CAST({v} AS BLOB))) "
                            f"FROM events WHERE {cond}", wp
                        ).fetchone()
                        off = np.zeros(m + 1, dtype=np.int64)
                        np.cumsum(np.asarray(_split_ints(lens, m)), out=off[1:])
                        arr = pa.LargeStringArray.from_buffers(m, pa.py_buffer(off), pa.py_buffer(data or b""))
                    if isnull is not None and isnull.any():
                        arr = pc.if_else(pa.array(isnull), pa.scalar(None, arr.type), arr)
                    out[c] = arr.cast(pa.string())
                for c in ints:
                    out[c] = _split_ints(row[at], m)
                    at += 1
                if floats:
                    fr = cur.execute(f"SELECT {_q(floats)} FROM events WHERE {cond} ORDER BY id", wp).fetchall()
                    fa = np.fromiter(itertools.chain.from_iterable(fr), np.float64, m * len(floats)).reshape(m, len(floats))
                    for j, c in enumerate(floats):
                        out[c] = fa[:, j]
                order = np.argsort(ids, kind="stable")
                if (order != np.arange(m)).any():  # group_concat order is unspecified: sort by id
                    # (the float query has ORDER BY id already)
                    for c in text + ints:
                        out[c] = out[c].take(pa.array(order))
                parts.append(pa.table({c: out[c] for c in columns}))
    finally:
        cur.close()
    if not parts:
        return pa.table({c: pa.array([], schema.field(c).type) for c in columns})
    return pa.concat_tables(parts) if len(parts) > 1 else parts[0]
