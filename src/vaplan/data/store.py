"""The trial store: SQLite (WAL) by default, PostgreSQL by URL, through SQLAlchemy 2 Core.

The tables:

- ``events``: one row per validated execution (the :data:`~vaplan.data.schema.COLUMNS`), plus
  ``row_hash`` (unique, 16 bytes: the row's content hash, MurmurHash3 x64 128 of its canonical
  encoding, see :mod:`vaplan.data._hash`; the same row never lands twice), ``import_id`` and an
  autoincrement ``id`` (insertion order);
- ``imports``: one row per import: file name, ``file_hash`` (unique: the same file twice adds
  nothing), format, counts (rows read, added, duplicates, rejected), time;
- ``rejects``: every refused row: import, file, row number, reason, raw text;
- ``meta``: key/value: the row-hash scheme (a store written under another scheme is refused, since
  its hashes would not match and dedup would silently stop working).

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
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vaplan._urls import check_url, redact_url
from vaplan.data._hash import HASH_VERSION, row_hashes
from vaplan.data._tables import define_tables
from vaplan.data.backends import backend_for
from vaplan.data.progress import Stages, stages
from vaplan.data.schema import COLUMNS, Event, Reject, arrow_schema, check_int64, normalize
from vaplan.errors import InputError, require

__all__ = ["TrialStore", "ImportSummary", "TaskSelection", "open_store", "store_url", "redact_url", "task_hash",
           "task_structure_hash", "WHERE_KEYS", "SCHEMA_VERSION"]

#: Columns ``events(where=...)`` and ``--where`` accept.
WHERE_KEYS: tuple[str, ...] = (
    "trial_id", "operator", "condition", "trial_index", "node", "subtask", "mode", "result",
    "next_node", "level", "plan",
)
_INT_COLS = {"trial_index", "level"}
CHUNK = 100_000
#: Version of the store's tables (1: events, imports, rejects, meta; 2: + trial_tasks;
#: 3: + trial_tasks.task_structure).
SCHEMA_VERSION = 3


@dataclass(frozen=True)
class TaskSelection:
    """Which trials of a store a task's commands use (:meth:`TrialStore.events_of_task`).

    Attributes
    ----------
    of_task : int
        Trials recorded as trials of the task (by its identity: the structure hash; rows from
        before structure hashes were recorded, by the task's name).
    unknown : int
        Trials whose task was never recorded (imports without ``--task``, stores from before),
        used as well.
    other : int
        Trials of other tasks: skipped.
    """

    of_task: int
    unknown: int
    other: int

    def to_dict(self) -> dict:
        """``{"of_task", "unknown", "skipped_other_tasks"}`` (trial counts)."""
        return {"of_task": self.of_task, "unknown": self.unknown, "skipped_other_tasks": self.other}

    def describe(self) -> str | None:
        """One line when some trials were skipped or of unknown task, else ``None``."""
        if not self.other and not self.unknown:
            return None
        used = f"{self.of_task} trial{'s' * (self.of_task != 1)} of this task"
        if self.unknown:
            used += f" and {self.unknown} of unknown task"
        skipped = f"; skipped {self.other} trial{'s' * (self.other != 1)} of other tasks (--all-tasks uses them)" \
            if self.other else ""
        return f"used {used}{skipped}"


@dataclass(frozen=True)
class ImportSummary:
    """What one import did.

    Attributes
    ----------
    file : str
        The imported file.
    format : str
        Its format (``csv``, ``jsonl``, ``parquet`` or ``rosbag``).
    rows : int
        Rows read.
    added : int
        Valid rows added to the store.
    duplicates : int
        Valid rows already in the store (same content), not added again.
    rejected : int
        Rows that failed validation (stored in the rejects table).
    skipped : bool
        True when the same file (by content hash) was already in; nothing was read.
    rejects : tuple of Reject
        The rejected rows (file, row, reason).
    seconds : float
        Wall time of the import.
    """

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
        """One entry of ``imports`` in the JSON of ``vaplan trials import --json``.

        Returns
        -------
        dict
            Keys ``file``, ``format``, ``rows``, ``added``, ``duplicates``, ``rejected``,
            ``skipped`` and ``rejects`` (a list of ``{"file", "row", "reason"}``).
        """
        return {
            "file": self.file, "format": self.format, "rows": self.rows, "added": self.added,
            "duplicates": self.duplicates, "rejected": self.rejected, "skipped": self.skipped,
            "rejects": [{"file": r.file, "row": r.row, "reason": r.reason} for r in self.rejects],
        }


def store_url(store: str | os.PathLike) -> str:
    """An SQLAlchemy URL for ``store``: a path means SQLite; ``postgresql://`` uses psycopg 3.

    Parameters
    ----------
    store : str or os.PathLike
        A file path, ``sqlite://...`` or ``postgresql://...`` URL.

    Returns
    -------
    str
        The SQLAlchemy URL.
    """
    s = os.fspath(store)
    check_url(s)
    if "://" not in s:
        return f"sqlite:///{s}"
    if s.startswith(("postgresql://", "postgres://")):
        return "postgresql+psycopg://" + s.split("://", 1)[1]
    return s


def open_store(store: str | os.PathLike, *, create: bool = True, busy_timeout: float = 60.0) -> TrialStore:
    """Open (and create if needed) the trial store at a path or URL.

    Parameters
    ----------
    store : str or os.PathLike
        A SQLite file, ``sqlite:///path``, ``sqlite://`` (in memory) or ``postgresql://...``.
    create : bool, default True
        Create the database and its tables when missing.
    busy_timeout : float, default 60.0
        Seconds a write waits for another process writing the same SQLite store (a concurrent
        import) before it fails with one line.

    Returns
    -------
    TrialStore
        The open store.

    Examples
    --------
    >>> from vaplan.data import open_store
    >>> st = open_store("sqlite://")      # in memory
    >>> st.count()
    0
    """
    return TrialStore(store_url(store), create=create, busy_timeout=busy_timeout)


class TrialStore:
    """A trial-event store. Use :func:`open_store`; close with :meth:`close` or a ``with`` block.

    Parameters
    ----------
    url : str
        The SQLAlchemy URL (:func:`store_url`).
    create : bool, default True
        Create the database and its tables when missing.
    busy_timeout : float, default 60.0
        Seconds a SQLite write waits for another writer.

    Examples
    --------
    >>> from vaplan.data import open_store
    >>> with open_store("sqlite://") as st:
    ...     st.count()
    0
    """

    def __init__(self, url: str, *, create: bool = True, busy_timeout: float = 60.0):
        sa = require("sqlalchemy", "data")
        self.url = url
        self._sa = sa
        self.backend = backend_for(url)
        try:
            self.engine = self.backend.create_engine(sa, url, create=create, busy_timeout=busy_timeout)
        except (ImportError, sa.exc.NoSuchModuleError, sa.exc.ArgumentError, ValueError) as exc:
            raise InputError(_no_driver(url, exc), source=redact_url(url)) from None
        self.dialect = self.engine.dialect.name
        self.metadata, tables = define_tables(sa)
        self.t_imports, self.t_events, self.t_rejects, self.t_meta, self.t_trial_tasks = (
            tables[k] for k in ("imports", "events", "rejects", "meta", "trial_tasks"))
        try:
            existed = self._check_existing()  # read only: a store refused is a store untouched
            self.backend.ready(self.engine)
            self.metadata.create_all(self.engine)
            self._check_meta(existed)
        except sa.exc.OperationalError as exc:
            raise InputError(redact_url(url, f"cannot open trial store: {_first_line(exc.orig)}"),
                             source=redact_url(url)) from None
        except sa.exc.DatabaseError as exc:
            raise InputError(redact_url(url, f"not a trial store: {_first_line(exc.orig)}"),
                             source=redact_url(url)) from None

    def _check_existing(self) -> bool:
        """Refuse, before anything is written, a database that is not a trial store this vaplan can
        use: a foreign ``events`` table, or a store of another row-hash scheme or a newer schema.
        Returns whether the store's tables exist already."""
        sa = self._sa
        insp = sa.inspect(self.engine)
        tables = set(insp.get_table_names())
        if "events" not in tables:
            return False
        if "row_hash" not in {c["name"] for c in insp.get_columns("events")}:  # every vaplan store has it
            raise InputError("not a vaplan trial store: it has a table 'events' of its own (no row_hash column); "
                             "nothing was changed", source=redact_url(self.url))
        got, version = "blake2b-hex (vaplan before the bulk import)", None
        if "meta" in tables:
            t = self.t_meta
            with self.engine.connect() as c:
                rows = dict(c.execute(sa.select(t.c.key, t.c.value).where(t.c.key.in_(("row_hash", "schema")))).all())
            got, version = rows.get("row_hash", got), rows.get("schema")
        self._refuse_scheme(got, version)
        return True

    def _refuse_scheme(self, got: str | None, version: str | None) -> None:
        if version is not None and (not str(version).isdigit() or int(version) > SCHEMA_VERSION):
            raise InputError(f"trial store schema {version} is newer than this vaplan's "
                             f"({SCHEMA_VERSION}); upgrade vaplan", source=redact_url(self.url))
        if got is not None and got != HASH_VERSION:
            raise InputError(
                f"trial store written with row hashes {got!r}, this vaplan uses {HASH_VERSION!r}; "
                "export it with the vaplan that wrote it and import the file into a new store",
                source=redact_url(self.url),
            )

    def _check_meta(self, existed: bool) -> None:
        """Record the row-hash scheme and the schema version in a new store; refuse a store written
        under another row-hash scheme; migrate an older schema in place (``create_all`` has added
        the missing tables; the version is recorded)."""
        sa, t = self._sa, self.t_meta
        for attempt in range(2):
            try:
                with self.engine.begin() as c:
                    got = c.execute(sa.select(t.c.value).where(t.c.key == "row_hash")).scalar()
                    if got is None and existed:
                        got = "blake2b-hex (vaplan before the bulk import)"
                    if got is None:
                        c.execute(t.insert().values(key="row_hash", value=HASH_VERSION))
                    version = c.execute(sa.select(t.c.value).where(t.c.key == "schema")).scalar()
                    self._refuse_scheme(got, version)  # (another process may have just created it)
                    if version is None:
                        c.execute(t.insert().values(key="schema", value=str(SCHEMA_VERSION)))
                    elif int(version) < SCHEMA_VERSION:
                        self._migrate(c)
                        c.execute(t.update().where(t.c.key == "schema").values(value=str(SCHEMA_VERSION)))
                break
            except sa.exc.IntegrityError:  # another process created the store at the same moment
                if attempt:
                    raise

    def _migrate(self, conn) -> None:
        """Bring an older store's tables to :data:`SCHEMA_VERSION` in place (``create_all`` has
        added missing tables; a missing column is added here, empty)."""
        sa = self._sa
        have = {c["name"] for c in sa.inspect(conn).get_columns("trial_tasks")}
        if "task_structure" not in have:
            conn.execute(sa.text("ALTER TABLE trial_tasks ADD COLUMN task_structure VARCHAR(64)"))

    # -- context management -------------------------------------------------------------------
    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- writing ----------------------------------------------------------------------------------
    def has_file(self, file_hash: str) -> bool:
        return self.import_record(file_hash) is not None

    def import_record(self, file_hash: str) -> dict | None:
        """The ``imports`` row of the file with this content hash (``None``: never imported)."""
        sa = self._sa
        with self.engine.connect() as c:
            row = c.execute(sa.select(self.t_imports).where(self.t_imports.c.file_hash == file_hash)).mappings().first()
            return None if row is None else dict(row)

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
        task=None,
        task_id: str | None = None,
        on_chunk: Callable[[int, int], None] | None = None,
    ) -> ImportSummary:
        """Insert a validated event table (from :func:`~vaplan.data.schema.normalize`) in one
        transaction, skipping rows already stored (by content hash) and recording ``rejects``.

        With ``file_hash`` set, a second call with the same hash adds nothing (``skipped=True``).
        ``progress=True`` shows a bar on a terminal for long tables. With ``task`` (a
        :class:`~vaplan.model.Task`) and/or ``task_id``, every trial of the table is recorded as a
        trial of that task (:meth:`tag_trials`), in the same transaction. ``on_chunk(loaded, total)``
        is called after each chunk of :data:`CHUNK` rows is loaded, inside the transaction (nothing
        is committed before the last): a place to watch a long import, or to interrupt one.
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
                    if on_chunk is not None:
                        on_chunk(hi, n)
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
                if (task is not None or task_id is not None) and n:
                    trial_ids = table.column("trial_id").unique().to_pylist()
                    self._tag(conn, trial_ids, task, task_id)
        except sa.exc.IntegrityError as exc:  # pragma: no cover - a concurrent import of the same file
            if file_hash is not None and self.has_file(file_hash):
                return ImportSummary(file, format, n_read, 0, 0, 0, skipped=True)
            raise InputError(redact_url(self.url, f"store refused the import: {_first_line(exc.orig)}"),
                             source=file) from None
        except (sa.exc.DBAPIError, *self.backend.errors) as exc:
            damaged = self.backend.damage(getattr(exc, "orig", exc))
            if damaged is not None:
                raise damaged from None
            raise InputError(redact_url(self.url, f"store refused the import: {_first_line(getattr(exc, 'orig', exc))}"),
                             source=file) from None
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
        task_id: str | None = None,
    ) -> ImportSummary:
        """Validate and insert events (``Event`` objects or row mappings) in one transaction.

        With ``task`` the events are checked against it and their trials recorded as trials of
        that task (``task_id`` names it explicitly; default ``name#content-hash``).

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
        return self.add_table(table, file=source, format="api", rejects=rejects, task=task, task_id=task_id)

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
                vals = [check_int64(x, name=k, place="where") for x in vals]
            else:
                vals = [str(x) for x in vals]
            items.append((k, vals))
        return items

    def _where(self, where: Mapping[str, Any] | None):
        return [
            self.t_events.c[k].in_(vals) if len(vals) > 1 else self.t_events.c[k] == vals[0]
            for k, vals in self._where_items(where)
        ]

    def events(self, where: Mapping[str, Any] | None = None, *, columns: Sequence[str] = COLUMNS,
               task=None):
        """Stored events as a pyarrow Table in insertion order.

        ``where`` maps a column (:data:`WHERE_KEYS`) to a value or a list of values (any of them).
        ``columns`` picks (and orders) the columns read; fewer columns load faster. ``task`` (a
        :class:`~vaplan.model.Task`, a task name, or ``{"task_id": ...}``) keeps only the trials
        recorded as trials of that task, plus trials whose task was never recorded
        (:meth:`events_of_task` also says how many of each).
        """
        pa = require("pyarrow", "data")
        columns = tuple(columns)
        if task is not None:
            return self.events_of_task(task, where, columns=columns)[0]
        for c in columns:
            if c not in COLUMNS:
                raise InputError(f"unknown column {c!r} (one of {', '.join(COLUMNS)})", place="columns")
        items = self._where_items(where)
        schema = arrow_schema()
        with self.engine.connect() as conn:
            tb = self.backend.read(conn, self, items, columns, where)
        return tb.cast(pa.schema([schema.field(c) for c in columns]))

    # -- trials and their tasks ---------------------------------------------------------------------
    def tag_trials(self, trial_ids: Iterable[str], task=None, *, task_id: str | None = None) -> None:
        """Record ``trial_ids`` as trials of ``task`` (and/or the explicit ``task_id``)."""
        with self.engine.begin() as conn:
            self._tag(conn, list(trial_ids), task, task_id)

    def _tag(self, conn, trial_ids: list, task, task_id: str | None) -> None:
        sa, t = self._sa, self.t_trial_tasks
        if task is not None:
            name, digest = task.name, task_hash(task)
            tid = task_id or f"{name}#{digest[:16]}"
        elif task_id:
            name, digest, tid = task_id, None, task_id
        else:
            raise TypeError("trials are tagged with a task or a task_id")
        shape = task_structure_hash(task) if task is not None else None
        have = {r[0] for r in conn.execute(sa.select(t.c.trial_id).where(t.c.task_id == tid))}
        new = [x for x in dict.fromkeys(trial_ids) if x not in have]
        now = time.time()
        for lo in range(0, len(new), 10_000):
            conn.execute(t.insert(), [{"trial_id": x, "task_id": tid, "task_name": name, "task_hash": digest,
                                       "task_structure": shape, "recorded_at": now} for x in new[lo:lo + 10_000]])

    def trial_tasks(self) -> list[dict]:
        """Every recorded (trial, task) pair: ``trial_id``, ``task_id``, ``task_name``, ``task_hash``,
        ``task_structure``."""
        sa, t = self._sa, self.t_trial_tasks
        with self.engine.connect() as conn:
            rows = conn.execute(sa.select(t.c.trial_id, t.c.task_id, t.c.task_name, t.c.task_hash,
                                          t.c.task_structure)).mappings()
            return [dict(r) for r in rows]

    def events_of_task(self, task, where: Mapping[str, Any] | None = None, *,
                       columns: Sequence[str] = COLUMNS):
        """The events of ``task``'s trials (as :meth:`events` with ``task``) and which trials those are.

        A :class:`~vaplan.model.Task` is matched by its identity, the structure hash
        (:func:`task_structure_hash`: the same graph, whatever its numbers or its name, so a skeleton
        and the file fitted from it are one task, and two tasks of the same name are two); trials
        recorded before structure hashes were, by the task's name. A task name matches by name,
        ``{"task_id": ID}`` by that id. Trials whose task was never recorded are used too.

        Returns
        -------
        (pyarrow.Table, TaskSelection)
        """
        pa = require("pyarrow", "data")
        pc = require("pyarrow.compute", "data")
        columns = tuple(columns)
        extra = () if "trial_id" in columns else ("trial_id",)
        table = self.events(where, columns=columns + extra)
        ids = table.column("trial_id")
        present = set(pc.unique(ids).to_pylist()) if table.num_rows else set()
        pairs = [p for p in self.trial_tasks() if p["trial_id"] in present]
        if isinstance(task, Mapping):
            want = str(task["task_id"])
            mine = {p["trial_id"] for p in pairs if p["task_id"] == want}
        elif isinstance(task, str):
            mine = {p["trial_id"] for p in pairs if p["task_name"] == task}
        else:
            shape = task_structure_hash(task)
            mine = {p["trial_id"] for p in pairs if p["task_structure"] == shape
                    or (p["task_structure"] is None and p["task_name"] == task.name)}
        known = {p["trial_id"] for p in pairs}
        unknown = present - known
        if known - mine:
            keep = pc.or_(pc.is_in(ids, value_set=pa.array(sorted(mine), pa.string())),
                          pc.invert(pc.is_in(ids, value_set=pa.array(sorted(known), pa.string()))))
            table = table.filter(keep)
        return table.select(list(columns)), TaskSelection(len(mine), len(unknown), len(known - mine))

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


def _no_driver(url: str, exc: BaseException) -> str:
    """Why SQLAlchemy cannot open ``url`` (a driver not installed, a dialect it does not know)."""
    scheme = url.split("://", 1)[0]
    why = exc.name if isinstance(exc, ImportError) and exc.name else _first_line(exc)
    return redact_url(url, f"cannot open a {scheme} store: no driver ({why}); vaplan's stores are SQLite files "
                           "and PostgreSQL through psycopg 3 (postgresql://user@host/database)")


def _first_line(exc: object) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


def task_hash(task) -> str:
    """SHA-256 of a task's canonical JSON document (:func:`vaplan.model.task_to_dict`): the same
    task gives the same hash whichever file format or key order it was written in."""
    import hashlib
    import json

    from vaplan.model import task_to_dict

    doc = json.dumps(task_to_dict(task), sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(doc.encode("utf-8")).hexdigest()


def task_structure_hash(task) -> str:
    """SHA-256 of a task's structure: its identity in the trial store.

    The structure is the start node, the subtask ids and, per node, its kind, its subtask and, per
    mode it offers, each outcome group's targets; numbers (costs, probabilities), failure
    destinations, names, descriptions, units and annotations are left out. So a skeleton and the
    file ``vaplan fit`` writes from it (other numbers, learned ``failure_to``) are the same task,
    and two tasks that share a name but not a graph are not.
    """
    import hashlib
    import json

    nodes = {}
    for nid, n in task.nodes.items():
        modes = {m: [sorted(o.to for o in g.outcomes) for g in md.groups] for m, md in n.modes.items()}
        nodes[nid] = [n.kind, n.subtask, modes]
    doc = json.dumps({"start": task.start, "subtasks": sorted(task.subtasks), "nodes": nodes},
                     sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(doc.encode("utf-8")).hexdigest()
