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

This module is the store's API (:class:`TrialStore`, :func:`open_store`, :class:`TrialRecorder`);
the tables are defined in :mod:`vaplan.data._tables` and the per-database bulk paths (SQLite's
``INSERT OR IGNORE`` and ``group_concat`` reads, PostgreSQL's ``COPY``) in
:mod:`vaplan.data.backends`.

Every import is one transaction: a crash or ``kill -9`` mid-import leaves the store as it was.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vaplan.data._hash import HASH_VERSION, row_hashes
from vaplan.data._progress import Stages, stages
from vaplan.data._tables import define_tables
from vaplan.data.backends import backend_for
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


class TrialStore:
    """A trial-event store. Use :func:`open_store`; close with :meth:`close` or a ``with`` block."""

    def __init__(self, url: str, *, create: bool = True):
        sa = require("sqlalchemy", "data")
        self.url = url
        self._sa = sa
        self.backend = backend_for(url)
        self.engine = self.backend.create_engine(sa, url, create=create)
        self.dialect = self.engine.dialect.name
        self.metadata, tables = define_tables(sa)
        self.t_imports, self.t_events, self.t_rejects, self.t_meta = (
            tables[k] for k in ("imports", "events", "rejects", "meta"))
        try:
            existed = sa.inspect(self.engine).has_table("events")
            self.metadata.create_all(self.engine)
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
        except (sa.exc.DBAPIError, *self.backend.errors) as exc:
            raise InputError(f"store refused the import: {getattr(exc, 'orig', exc)}".splitlines()[0], source=file) from None
        finally:
            if owned:
                bar.close()
        return ImportSummary(
            file, format, n_read, added, n - added, len(rejects), rejects=tuple(rejects),
            seconds=time.perf_counter() - t0,
        )

    def _loader(self, conn, import_id: int):
        return self.backend.loader(conn, import_id, self)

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
            tb = self.backend.read(conn, self, items, columns, where)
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
