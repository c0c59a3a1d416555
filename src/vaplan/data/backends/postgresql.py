"""The PostgreSQL backend of the trial store (psycopg 3): ``COPY`` in, ``COPY`` out.

A chunk is written as CSV by pyarrow and copied into a temporary staging table, then moved with
``INSERT ... SELECT ... ON CONFLICT (row_hash) DO NOTHING``; reads are ``COPY ... TO STDOUT``
parsed by pyarrow's CSV reader.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vaplan.data.backends import Backend
from vaplan.data.backends._common import NAMES as _NAMES
from vaplan.data.backends._common import quote as _q
from vaplan.data.schema import COLUMNS, arrow_schema
from vaplan.errors import require

__all__ = ["PostgresBackend"]


class PostgresBackend(Backend):
    """``postgresql://`` URLs through psycopg 3."""

    dialect = "postgresql"

    def __init__(self) -> None:
        psycopg = require("psycopg", "data")
        self.errors = (psycopg.Error,)

    def loader(self, conn, import_id: int, store) -> Any:
        return _PostgresLoader(conn, import_id)

    def read(self, conn, store, items: list[tuple[str, list]], columns: Sequence[str],
             where: Mapping[str, Any] | None):
        return _read_postgres(conn.connection.dbapi_connection, items, columns)


class _PostgresLoader:
    """``COPY`` each chunk (CSV written by pyarrow) into a temporary staging table, then one
    ``INSERT ... SELECT ... ORDER BY id ON CONFLICT (row_hash) DO NOTHING`` (file order kept)."""

    def __init__(self, conn, import_id: int):
        self.raw = conn.connection.dbapi_connection
        self.import_id = int(import_id)
        with self.raw.cursor() as cur:
            cur.execute("CREATE TEMP TABLE IF NOT EXISTS _vaplan_load (LIKE events) ON COMMIT DELETE ROWS")
            cur.execute("TRUNCATE _vaplan_load")

    def load(self, chunk, hashes: np.ndarray, lo: int) -> int:
        pa = require("pyarrow", "data")
        pcsv = require("pyarrow.csv", "data")
        m = chunk.num_rows
        hexd = np.frombuffer(b"0123456789abcdef", dtype=np.uint8)
        txt = np.empty((m, 34), dtype=np.uint8)
        txt[:, 0], txt[:, 1] = ord("\\"), ord("x")
        txt[:, 2::2] = hexd[hashes >> 4]
        txt[:, 3::2] = hexd[hashes & 15]
        keys = pa.StringArray.from_buffers(m, pa.py_buffer(np.arange(0, 34 * (m + 1), 34, dtype=np.int32)), pa.py_buffer(txt))
        tb = pa.table({
            "id": pa.array(np.arange(lo, lo + m, dtype=np.int64)),
            "row_hash": keys,
            "import_id": pa.array(np.full(m, self.import_id, dtype=np.int64)),
            **{c: chunk.column(c) for c in COLUMNS},
        })
        sink = io.BytesIO()
        pcsv.write_csv(tb, sink, write_options=pcsv.WriteOptions(include_header=False, quoting_style="all_valid"))
        data = sink.getvalue()
        with self.raw.cursor() as cur, cur.copy(f"COPY _vaplan_load ({_q(('id', *_NAMES))}) FROM STDIN (FORMAT csv)") as cp:
            step = 8 << 20
            for i in range(0, len(data), step):
                cp.write(data[i : i + step])
        return 0

    def finish(self) -> int:
        with self.raw.cursor() as cur:
            cur.execute(
                f"INSERT INTO events ({_q(_NAMES)}) SELECT {_q(_NAMES)} FROM _vaplan_load ORDER BY id "
                "ON CONFLICT (row_hash) DO NOTHING"
            )
            return max(cur.rowcount, 0)


def _read_postgres(raw, items: list[tuple[str, list]], columns: Sequence[str]):
    """Events from PostgreSQL: ``COPY (SELECT ... ORDER BY id) TO STDOUT (FORMAT csv)``, parsed by
    pyarrow (PostgreSQL writes floats in shortest exact form; NULL unquoted, '' quoted)."""
    pa = require("pyarrow", "data")
    pcsv = require("pyarrow.csv", "data")
    from psycopg import sql

    schema = arrow_schema()
    conds = [
        sql.SQL("{} IN ({})").format(sql.Identifier(k), sql.SQL(", ").join(sql.Literal(v) for v in vals))
        for k, vals in items
    ]
    where = sql.SQL(" WHERE ") + sql.SQL(" AND ").join(conds) if conds else sql.SQL("")
    stmt = sql.SQL("COPY (SELECT {} FROM events{} ORDER BY id) TO STDOUT (FORMAT csv)").format(
        sql.SQL(", ").join(sql.Identifier(c) for c in columns), where
    )
    buf = io.BytesIO()
    with raw.cursor() as cur, cur.copy(stmt) as cp:
        for block in cp:
            buf.write(block)
    data = buf.getvalue()
    if not data:
        return pa.table({c: pa.array([], schema.field(c).type) for c in columns})
    return pcsv.read_csv(
        pa.py_buffer(data),
        read_options=pcsv.ReadOptions(column_names=list(columns), block_size=16 << 20),
        parse_options=pcsv.ParseOptions(newlines_in_values=True),
        convert_options=pcsv.ConvertOptions(
            column_types={c: schema.field(c).type for c in columns}, null_values=[""],
            strings_can_be_null=True, quoted_strings_can_be_null=False,
        ),
    )
