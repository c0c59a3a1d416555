"""The trial store: SQLite (WAL) by default, PostgreSQL by URL, through SQLAlchemy 2 Core.

Tables
------
``events``   one row per validated execution (the :data:`~vaplan.data.schema.COLUMNS`), plus
             ``row_hash`` (unique: a row's content hash, so the same row never lands twice),
             ``import_id`` and an autoincrement ``id`` (insertion order).
``imports``  one row per import: file name, ``file_hash`` (unique: the same file twice adds
             nothing), format, counts (rows read, added, duplicates, rejected), time.
``rejects``  every refused row: import, file, row number, reason, raw text.

Every import is one transaction: a crash or ``kill -9`` mid-import leaves the store as it was.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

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


def _row_hash(table) -> list[str]:
    cols = [table.column(c).to_pylist() for c in COLUMNS]
    out = []
    b2 = hashlib.blake2b
    for r in zip(*cols, strict=True):
        out.append(b2("\x1f".join("" if v is None else repr(v) if isinstance(v, float) else str(v) for v in r).encode(), digest_size=16).hexdigest())
    return out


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
            sa.Column("row_hash", S(32), nullable=False, unique=True),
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
        self.metadata = md
        try:
            md.create_all(self.engine)
        except sa.exc.OperationalError as exc:
            raise InputError(f"cannot open trial store: {exc.orig}", source=url) from None
        except sa.exc.DatabaseError as exc:
            raise InputError(f"not a trial store: {exc.orig}", source=url) from None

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
        progress: bool = False,
    ) -> ImportSummary:
        """Insert a validated event table (from :func:`~vaplan.data.schema.normalize`) in one
        transaction, skipping rows already stored (by content hash) and recording ``rejects``.

        With ``file_hash`` set, a second call with the same hash adds nothing (``skipped=True``).
        """
        sa = self._sa
        t0 = time.perf_counter()
        n_read = rows_read if rows_read is not None else table.num_rows + len(rejects)
        if file_hash is not None and self.has_file(file_hash):
            return ImportSummary(file, format, n_read, 0, 0, 0, skipped=True, seconds=time.perf_counter() - t0)
        hashes = _row_hash(table)
        cols = [table.column(c).to_pylist() for c in COLUMNS]
        n = table.num_rows
        pause = os.environ.get("VAPLAN_TEST_PAUSE_AFTER_CHUNK")  # test hook: kill-mid-import test
        bar = _progress(progress and n > CHUNK, f"importing {os.path.basename(file)}", n)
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
                for lo in range(0, n, CHUNK):
                    hi = min(n, lo + CHUNK)
                    rows = [
                        (h, import_id, *r)
                        for h, r in zip(hashes[lo:hi], zip(*(c[lo:hi] for c in cols), strict=True), strict=True)
                    ]
                    added += self._bulk_insert(conn, rows)
                    if bar is not None:
                        bar[0].update(bar[1], advance=hi - lo)
                    if pause and lo == 0:
                        with open(pause, "w") as fh:
                            fh.write(str(os.getpid()))
                        time.sleep(120)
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
        finally:
            if bar is not None:
                bar[0].stop()
        return ImportSummary(
            file, format, n_read, added, n - added, len(rejects), rejects=tuple(rejects),
            seconds=time.perf_counter() - t0,
        )

    def _bulk_insert(self, conn, rows: list[tuple]) -> int:
        names = ("row_hash", "import_id", *COLUMNS)
        raw = conn.connection.dbapi_connection
        if self.dialect == "sqlite":
            cur = raw.cursor()
            qcols = ", ".join(f'"{c}"' for c in names)
            cur.executemany(
                f"INSERT OR IGNORE INTO events ({qcols}) VALUES ({', '.join('?' * len(names))})", rows
            )
            count = cur.rowcount
            cur.close()
            return count
        if self.dialect == "postgresql":
            qcols = ", ".join(f'"{c}"' for c in names)
            with raw.cursor() as cur:
                cur.execute(
                    "CREATE TEMP TABLE IF NOT EXISTS _vaplan_load (LIKE events INCLUDING DEFAULTS) ON COMMIT DELETE ROWS"
                )
                cur.execute("TRUNCATE _vaplan_load")
                with cur.copy(f"COPY _vaplan_load ({qcols}) FROM STDIN") as cp:
                    for r in rows:
                        cp.write_row(r)
                cur.execute(
                    f"INSERT INTO events ({qcols}) SELECT {qcols} FROM _vaplan_load "
                    "ON CONFLICT (row_hash) DO NOTHING"
                )
                return cur.rowcount
        # any other SQLAlchemy backend: row by row through Core (slow, portable)
        count = 0
        for r in rows:
            try:
                with conn.begin_nested():
                    conn.execute(self.t_events.insert().values(dict(zip(names, r, strict=True))))
                count += 1
            except self._sa.exc.IntegrityError:
                pass
        return count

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
    def _where(self, where: Mapping[str, Any] | None):
        clauses = []
        for k, v in (where or {}).items():
            if k not in WHERE_KEYS:
                raise InputError(f"unknown key {k!r} (one of {', '.join(WHERE_KEYS)})", place="where")
            col = self.t_events.c[k]
            vals = list(v) if isinstance(v, list | tuple | set | frozenset) else [v]
            if k in _INT_COLS:
                try:
                    vals = [int(x) for x in vals]
                except (TypeError, ValueError):
                    raise InputError(f"{k} must be an integer, got {v!r}", place="where") from None
            else:
                vals = [str(x) for x in vals]
            clauses.append(col.in_(vals) if len(vals) > 1 else col == vals[0])
        return clauses

    def events(self, where: Mapping[str, Any] | None = None, *, columns: Sequence[str] = COLUMNS):
        """Stored events as a pyarrow Table in insertion order.

        ``where`` maps a column (:data:`WHERE_KEYS`) to a value or a list of values (any of them).
        """
        sa = self._sa
        pa = require("pyarrow", "data")
        schema = arrow_schema()
        cols = [self.t_events.c[c] for c in columns]
        stmt = sa.select(*cols).where(*self._where(where)).order_by(self.t_events.c.id)
        with self.engine.connect() as conn:
            res = conn.execute(stmt)
            data = res.fetchall()
        if not data:
            return pa.table({c: pa.array([], schema.field(c).type) for c in columns})
        tr = list(zip(*data, strict=True))
        return pa.table({c: pa.array(v, schema.field(c).type) for c, v in zip(columns, tr, strict=True)})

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


def _progress(enabled: bool, label: str, total: int):
    if not enabled:
        return None
    import sys

    if not sys.stderr.isatty():
        return None
    from rich.progress import Progress

    p = Progress(transient=True)
    p.start()
    return p, p.add_task(label, total=total)

