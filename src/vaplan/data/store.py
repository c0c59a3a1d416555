"""The trial store: SQLite (WAL) by default, PostgreSQL by URL, through SQLAlchemy 2 Core.

Tables
------
``events``   one row per validated execution (the :data:`~vaplan.data.schema.COLUMNS`), plus
             ``row_hash`` (unique, 16 bytes: the row's content hash, MurmurHash3 x64 128 of its
             canonical encoding, see :mod:`vaplan.data._hash`; the same row never lands twice),
             ``import_id`` and an autoincrement ``id`` (insertion order).
``imports``  one row per import: file name, ``file_hash`` (unique: the same file twice adds
             nothing), format, counts (rows read, added, duplicates, rejected), time.
``rejects``  every refused row: import, file, row number, reason, raw text.
``meta``     key/value: the row-hash scheme (a store written under another scheme is refused,
             since its hashes would not match and dedup would silently stop working).

Bulk paths: SQLite inserts through the raw ``sqlite3`` connection (``INSERT OR IGNORE`` with
``executemany`` over column lists; the unique index does the dedup) and reads each text column as
one ``group_concat`` blob split by lengths into a pyarrow array; PostgreSQL loads a staging table
with ``COPY ... FROM STDIN (FORMAT csv)`` (written by pyarrow) and moves it with
``INSERT ... SELECT ... ON CONFLICT (row_hash) DO NOTHING``, and reads with ``COPY ... TO STDOUT``
parsed by pyarrow's CSV reader.

Every import is one transaction: a crash or ``kill -9`` mid-import leaves the store as it was.
"""

from __future__ import annotations

import contextlib
import io
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vaplan.data._hash import HASH_VERSION, row_hashes
from vaplan.data._progress import Stages, stages
from vaplan.data.schema import COLUMNS, Event, Reject, arrow_schema, normalize
from vaplan.errors import InputError, require

__all__ = ["TrialStore", "ImportSummary", "open_store", "store_url", "WHERE_KEYS"]

#: Columns ``events(where=...)`` and ``--where`` accept.
WHERE_KEYS: tuple[str, ...] = (
    "trial_id", "operator", "condition", "trial_index", "node", "subtask", "mode", "result",
    "next_node", "level", "plan",
)
_INT_COLS = {"trial_index", "level"}
CHUNK = 100_000
_SQLITE_CACHE_KIB = 128 * 1024  # page cache per connection (allocated as used)


@dataclass(frozen=True)
class ImportSummary:
    """What one import did. ``skipped`` is True when the same file (by content hash) was already in."""

    file: str
    format: str
    rows: int
    added: int
    duplicates: int
    rejected: int
    skipped: bool = False
    rejects: tuple[Reject, ...] = field(default=(), repr=False)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {
            "file": self.file, "format": self.format, "rows": self.rows, "added": self.added,
            "duplicates": self.duplicates, "rejected": self.rejected, "skipped": self.skipped,
            "rejects": [{"file": r.file, "row": r.row, "reason": r.reason} for r in self.rejects],
        }


def store_url(store: str | os.PathLike) -> str:
    """An SQLAlchemy URL for ``store``: a path means SQLite; ``postgresql://`` uses psycopg 3."""
    s = os.fspath(store)
    if "://" not in s:
        return f"sqlite:///{s}"
    if s.startswith(("postgresql://", "postgres://")):
        return "postgresql+psycopg://" + s.split("://", 1)[1]
    return s


def open_store(store: str | os.PathLike, *, create: bool = True) -> TrialStore:
    """Open (and create if needed) the trial store at a path or URL.

    Examples
    --------
    >>> from vaplan.data import open_store
    >>> st = open_store("sqlite://")      # in memory
    >>> st.count()
    0
    """
    return TrialStore(store_url(store), create=create)


class TrialStore:
    """A trial-event store. Use :func:`open_store`; close with :meth:`close` or a ``with`` block."""

    def __init__(self, url: str, *, create: bool = True):
        sa = require("sqlalchemy", "data")
        self.url = url
        self._sa = sa
        if url.startswith("sqlite"):
            path = url.split("sqlite:///", 1)[1] if "sqlite:///" in url else ""
            if path and not create and not os.path.exists(path):
                raise InputError("no such trial store", source=path)
            if path and os.path.dirname(path) and not os.path.isdir(os.path.dirname(path)):
                raise InputError("directory does not exist", source=path)
            self.engine = sa.create_engine(url)

            @sa.event.listens_for(self.engine, "connect")
            def _pragmas(dbapi_conn, _rec):  # WAL: readers never block the writer
                cur = dbapi_conn.cursor()
                if path:
                    cur.execute("PRAGMA journal_mode=WAL")
                cur.execute("PRAGMA synchronous=NORMAL")
                cur.execute(f"PRAGMA cache_size=-{_SQLITE_CACHE_KIB}")  # the row-hash index stays in memory
                cur.execute("PRAGMA temp_store=MEMORY")
                cur.close()
        else:
            if url.startswith("postgresql"):
                require("psycopg", "data")
            self.engine = sa.create_engine(url)
        self.dialect = self.engine.dialect.name
        md = sa.MetaData()
        S, F, I = sa.String, sa.Float, sa.BigInteger  # noqa: E741, N806
        pk = sa.BigInteger().with_variant(sa.Integer, "sqlite")
        self.t_imports = sa.Table(
            "imports", md,
            sa.Column("id", pk, primary_key=True, autoincrement=True),
            sa.Column("file", sa.Text, nullable=False),
            sa.Column("file_hash", S(64), nullable=True, unique=True),
            sa.Column("format", S(16), nullable=False),
            sa.Column("rows", I, nullable=False),
            sa.Column("added", I, nullable=False),
            sa.Column("duplicates", I, nullable=False),
            sa.Column("rejected", I, nullable=False),
            sa.Column("imported_at", F, nullable=False),
        )
        self.t_events = sa.Table(
            "events", md,
            sa.Column("id", pk, primary_key=True, autoincrement=True),
            sa.Column("row_hash", sa.LargeBinary(16), nullable=False, unique=True),
            sa.Column("import_id", I, nullable=True),
            sa.Column("trial_id", sa.Text, nullable=False),
            sa.Column("operator", sa.Text, nullable=False),
            sa.Column("condition", sa.Text, nullable=False),
            sa.Column("trial_index", I, nullable=False),
            sa.Column("node", sa.Text, nullable=False),
            sa.Column("subtask", sa.Text, nullable=False),
            sa.Column("mode", S(16), nullable=False),
            sa.Column("start", F, nullable=False),
            sa.Column("end", F, nullable=False),
            sa.Column("result", S(16), nullable=False),
            sa.Column("next_node", sa.Text, nullable=False),
            sa.Column("level", I, nullable=True),
            sa.Column("plan", sa.Text, nullable=False),
            sa.Column("features", sa.Text, nullable=True),
        )
        self.t_rejects = sa.Table(
            "rejects", md,
            sa.Column("id", pk, primary_key=True, autoincrement=True),
            sa.Column("import_id", I, nullable=True),
            sa.Column("file", sa.Text, nullable=False),
            sa.Column("row", I, nullable=False),
            sa.Column("reason", sa.Text, nullable=False),
            sa.Column("raw", sa.Text, nullable=False),
        )
        self.t_meta = sa.Table(
            "meta", md,
            sa.Column("key", S(64), primary_key=True),
            sa.Column("value", sa.Text, nullable=False),
        )
        self.metadata = md
        try:
            existed = sa.inspect(self.engine).has_table("events")
            md.create_all(self.engine)
            self._check_meta(existed)
        except sa.exc.OperationalError as exc:
            raise InputError(f"cannot open trial store: {exc.orig}", source=url) from None
        except sa.exc.DatabaseError as exc:
            raise InputError(f"not a trial store: {exc.orig}", source=url) from None

    def _check_meta(self, existed: bool) -> None:
        """Record the row-hash scheme in a new store; refuse a store written under another one."""
        sa, t = self._sa, self.t_meta
        for attempt in range(2):
            try:
                with self.engine.begin() as c:
                    got = c.execute(sa.select(t.c.value).where(t.c.key == "row_hash")).scalar()
                    if got is None and existed:
                        got = "blake2b-hex (vaplan before the bulk import)"
                    if got is None:
                        c.execute(t.insert().values(key="row_hash", value=HASH_VERSION))
                break
            except sa.exc.IntegrityError:  # another process created the store at the same moment
                if attempt:
                    raise
        if got is not None and got != HASH_VERSION:
            raise InputError(
                f"trial store written with row hashes {got!r}, this vaplan uses {HASH_VERSION!r}; "
                "export it with the vaplan that wrote it and import the file into a new store",
                source=self.url,
            )

    # -- context management -------------------------------------------------------------------
    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- writing ----------------------------------------------------------------------------------
    def has_file(self, file_hash: str) -> bool:
        sa = self._sa
        with self.engine.connect() as c:
            return c.execute(sa.select(self.t_imports.c.id).where(self.t_imports.c.file_hash == file_hash)).first() is not None

    def add_table(
        self,
        table,
        *,
        file: str = "<api>",
        file_hash: str | None = None,
        format: str = "api",
        rows_read: int | None = None,
        rejects: Sequence[Reject] = (),
        progress: bool | Stages = False,
    ) -> ImportSummary:
        """Insert a validated event table (from :func:`~vaplan.data.schema.normalize`) in one
        transaction, skipping rows already stored (by content hash) and recording ``rejects``.

        With ``file_hash`` set, a second call with the same hash adds nothing (``skipped=True``).
        ``progress=True`` shows a bar on a terminal for long tables.
        """
        sa = self._sa
        t0 = time.perf_counter()
        n_read = rows_read if rows_read is not None else table.num_rows + len(rejects)
        if file_hash is not None and self.has_file(file_hash):
            return ImportSummary(file, format, n_read, 0, 0, 0, skipped=True, seconds=time.perf_counter() - t0)
        n = table.num_rows
        bar, owned = stages(progress, rows=n)
        bar.stage(f"hashing {os.path.basename(file)}")
        hashes = row_hashes(table, COLUMNS)
        pause = os.environ.get("VAPLAN_TEST_PAUSE_AFTER_CHUNK")  # test hook: kill-mid-import test
        bar.stage(f"inserting {os.path.basename(file)}", total=n)
        added = 0
        try:
            with self.engine.begin() as conn:
                imp = conn.execute(
                    self.t_imports.insert().values(
                        file=file, file_hash=file_hash, format=format, rows=n_read, added=0,
                        duplicates=0, rejected=len(rejects), imported_at=time.time(),
                    )
                )
                import_id = imp.inserted_primary_key[0]
                loader = self._loader(conn, import_id)
                for lo in range(0, n, CHUNK):
                    hi = min(n, lo + CHUNK)
                    added += loader.load(table.slice(lo, hi - lo), hashes[lo:hi], lo)
                    bar.advance(hi - lo)
                    if pause and lo == 0:
                        with open(pause, "w") as fh:
                            fh.write(str(os.getpid()))
                        time.sleep(120)
                bar.stage("merging into the store")
                added += loader.finish()
                bar.stage("committing")
                if rejects:
                    conn.execute(
                        self.t_rejects.insert(),
                        [{"import_id": import_id, "file": r.file, "row": r.row, "reason": r.reason, "raw": r.raw} for r in rejects],
                    )
                conn.execute(
                    self.t_imports.update().where(self.t_imports.c.id == import_id).values(added=added, duplicates=n - added)
                )
        except sa.exc.IntegrityError as exc:  # pragma: no cover - a concurrent import of the same file
            if file_hash is not None and self.has_file(file_hash):
                return ImportSummary(file, format, n_read, 0, 0, 0, skipped=True)
            raise InputError(f"store refused the import: {exc.orig}", source=file) from None
        except (sa.exc.DBAPIError, _dbapi_errors()) as exc:
            raise InputError(f"store refused the import: {getattr(exc, 'orig', exc)}".splitlines()[0], source=file) from None
        finally:
            if owned:
                bar.close()
        return ImportSummary(
            file, format, n_read, added, n - added, len(rejects), rejects=tuple(rejects),
            seconds=time.perf_counter() - t0,
        )

    def _loader(self, conn, import_id: int):
        if self.dialect == "sqlite":
            return _SqliteLoader(conn, import_id)
        if self.dialect == "postgresql":
            return _PostgresLoader(conn, import_id)
        return _CoreLoader(conn, import_id, self)

    def add_events(
        self,
        events: Iterable[Event | Mapping[str, Any]],
        *,
        task=None,
        source: str = "<api>",
    ) -> ImportSummary:
        """Validate and insert events (``Event`` objects or row mappings) in one transaction.

        Invalid events are not inserted; they are recorded in the rejects table and returned in the
        summary (``row`` = 1-based position in ``events``). Re-adding stored events adds nothing.
        """
        pa = require("pyarrow", "data")
        defaults = {"operator": "", "condition": "", "trial_index": 1, "subtask": "", "next_node": "", "plan": ""}
        rows = [e.to_row() if isinstance(e, Event) else {**defaults, **e} for e in events]
        cols: dict[str, list] = {c: [] for c in COLUMNS}
        type_errors: dict[int, str] = {}
        for i, r in enumerate(rows):
            for c in COLUMNS:
                v = r.get(c)
                if c == "features" and isinstance(v, Mapping):
                    import json

                    v = json.dumps(dict(v), sort_keys=True)
                if v is None or isinstance(v, str):
                    cols[c].append(v)
                elif isinstance(v, bool) or not isinstance(v, int | float):
                    type_errors.setdefault(i, f"{c}: wrong type {type(v).__name__}")
                    cols[c].append(None)
                else:
                    cols[c].append(repr(float(v)) if isinstance(v, float) else str(v))
        arrays = {c: pa.array(v, pa.string()) for c, v in cols.items()}
        table, rejects = normalize(arrays, task=task, source=source, type_errors=type_errors)
        return self.add_table(table, file=source, format="api", rejects=rejects)

    @contextlib.contextmanager
    def trial(
        self,
        trial_id: str,
        *,
        operator: str = "",
        condition: str = "",
        trial_index: int = 1,
        level: int | None = None,
        plan: Iterable[str] | str = "",
        task=None,
    ) -> Iterator[TrialRecorder]:
        """Record one trial; its events are committed together when the block exits normally.

        >>> with store.trial("t1", operator="ana", level=2) as t:        # doctest: +SKIP
        ...     t.record(node="n1", subtask="P1", mode="manual", start=0, end=3.2,
        ...              result="success", next_node="n2")
        """
        rec = TrialRecorder(
            trial_id=trial_id, operator=operator, condition=condition, trial_index=trial_index,
            level=level, plan=plan if isinstance(plan, str) else ",".join(plan),
        )
        yield rec
        rec.summary = self.add_events(rec.events, task=task, source=f"<trial {trial_id}>")

    # -- reading -----------------------------------------------------------------------------------
    @staticmethod
    def _where_items(where: Mapping[str, Any] | None) -> list[tuple[str, list]]:
        """Validated ``(column, [values])`` pairs of a ``where`` mapping."""
        items = []
        for k, v in (where or {}).items():
            if k not in WHERE_KEYS:
                raise InputError(f"unknown key {k!r} (one of {', '.join(WHERE_KEYS)})", place="where")
            vals = list(v) if isinstance(v, list | tuple | set | frozenset) else [v]
            if k in _INT_COLS:
                try:
                    vals = [int(x) for x in vals]
                except (TypeError, ValueError):
                    raise InputError(f"{k} must be an integer, got {v!r}", place="where") from None
            else:
                vals = [str(x) for x in vals]
            items.append((k, vals))
        return items

    def _where(self, where: Mapping[str, Any] | None):
        return [
            self.t_events.c[k].in_(vals) if len(vals) > 1 else self.t_events.c[k] == vals[0]
            for k, vals in self._where_items(where)
        ]

    def events(self, where: Mapping[str, Any] | None = None, *, columns: Sequence[str] = COLUMNS):
        """Stored events as a pyarrow Table in insertion order.

        ``where`` maps a column (:data:`WHERE_KEYS`) to a value or a list of values (any of them).
        ``columns`` picks (and orders) the columns read; fewer columns load faster.
        """
        pa = require("pyarrow", "data")
        columns = tuple(columns)
        for c in columns:
            if c not in COLUMNS:
                raise InputError(f"unknown column {c!r} (one of {', '.join(COLUMNS)})", place="columns")
        items = self._where_items(where)
        schema = arrow_schema()
        with self.engine.connect() as conn:
            raw = conn.connection.dbapi_connection
            if self.dialect == "sqlite":
                tb = _read_sqlite(raw, items, columns)
            elif self.dialect == "postgresql":
                tb = _read_postgres(raw, items, columns)
            else:
                sa = self._sa
                stmt = sa.select(*[self.t_events.c[c] for c in columns]).where(*self._where(where)).order_by(self.t_events.c.id)
                data = conn.execute(stmt).fetchall()
                tr = list(zip(*data, strict=True)) if data else [[] for _ in columns]
                tb = pa.table({c: pa.array(v, schema.field(c).type) for c, v in zip(columns, tr, strict=True)})
        return tb.cast(pa.schema([schema.field(c) for c in columns]))

    def count(self, where: Mapping[str, Any] | None = None) -> int:
        sa = self._sa
        with self.engine.connect() as conn:
            return int(conn.execute(sa.select(sa.func.count()).select_from(self.t_events).where(*self._where(where))).scalar())

    def rejects(self) -> list[Reject]:
        sa = self._sa
        t = self.t_rejects
        with self.engine.connect() as conn:
            rows = conn.execute(sa.select(t.c.file, t.c.row, t.c.reason, t.c.raw).order_by(t.c.id)).fetchall()
        return [Reject(*r) for r in rows]

    def imports(self) -> list[dict]:
        sa = self._sa
        t = self.t_imports
        with self.engine.connect() as conn:
            rows = conn.execute(sa.select(t).order_by(t.c.id)).mappings().fetchall()
        return [dict(r) for r in rows]


@dataclass
class TrialRecorder:
    """Collects the events of one trial (see :meth:`TrialStore.trial`)."""

    trial_id: str
    operator: str = ""
    condition: str = ""
    trial_index: int = 1
    level: int | None = None
    plan: str = ""
    events: list[Event] = field(default_factory=list)
    summary: ImportSummary | None = None

    def record(
        self,
        *,
        node: str,
        mode: str,
        start: float,
        end: float,
        result: str,
        subtask: str = "",
        next_node: str = "",
        features: Mapping[str, Any] | None = None,
    ) -> Event:
        ev = Event(
            trial_id=self.trial_id, operator=self.operator, condition=self.condition,
            trial_index=self.trial_index, node=node, subtask=subtask, mode=mode, start=float(start),
            end=float(end), result=result, next_node=next_node, level=self.level, plan=self.plan,
            features=features,
        )
        self.events.append(ev)
        return ev


# -- bulk paths --------------------------------------------------------------------------------------
_NAMES = ("row_hash", "import_id", *COLUMNS)


def _q(names: Sequence[str]) -> str:
    return ", ".join(f'"{c}"' for c in names)


def _dbapi_errors() -> tuple[type[BaseException], ...]:
    """DBAPI error classes raised by the raw-connection paths (sqlite3, psycopg)."""
    import sqlite3

    out: list[type[BaseException]] = [sqlite3.DatabaseError]
    try:
        import psycopg

        out.append(psycopg.Error)
    except ImportError:  # pragma: no cover - the data extra brings psycopg
        pass
    return tuple(out)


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


class _CoreLoader:
    """Any other SQLAlchemy backend: row by row through Core, a savepoint per row (slow, portable)."""

    def __init__(self, conn, import_id: int, store: TrialStore):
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


_NULLABLE = frozenset({"level", "features"})  # the events columns that may be NULL
_READ_WINDOW = 1_000_000  # ids per SQLite read query (bounds the size of one group_concat blob)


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
    import itertools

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
                k = 2
                for c in text:
                    data = row[k]
                    k += 1
                    isnull = None
                    if c in nullable:
                        isnull = np.frombuffer(row[k].encode("ascii"), dtype=np.uint8) == ord("1")
                        k += 1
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
                    out[c] = _split_ints(row[k], m)
                    k += 1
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
