"""The runtime journal: recording executions crash-safely and forwarding them to the trial store.

Every module execution becomes one event row in the trial-data schema (:data:`vaplan.model.ROW_COLUMNS`:
``trial_id``, ``operator``, ``condition``, ``trial_index``, ``node``, ``subtask``, ``mode``, ``start``,
``end``, ``result``, ``next_node``, ``level``, ``plan``, ``features``) plus runtime columns: ``policy``,
``attempt``, ``group_index`` (the outcome group followed, Models I/II), ``reason`` (of a fault or
retry), ``wall_start``/``wall_end`` (``time.time()``), ``mono_start``/``mono_end``
(``time.monotonic()``), ``outcome_cost`` and ``failure_cost`` (charged at a fault: a trial-ending one, or a failure transition that
continues at the group's ``failure_to``).

A trial row says which policy, level and plan it ran, and its ``status``: ``running`` while the
executive works on it, then ``finished`` or ``stopped``; a trial whose process died (kill -9, power)
is marked ``incomplete`` by :meth:`SQLiteRecorder.recover` the next time the store is opened.

Crash safety: with ``durability="event"`` (the executive's default) each completed event is committed
before the next module starts (SQLite WAL, ``synchronous=NORMAL``: a killed process loses nothing
committed). Simulations write whole trials in one transaction (``durability="trial"``).

Any trial store (``vaplan.data.open_store``: SQLite or PostgreSQL): :func:`open_recorder`
keeps the crash-safe journal in a local SQLite file (the store itself when it is SQLite; otherwise a
file named after the store, see :func:`journal_path`, or a path you give) and forwards every event
to the store in exactly the trial-store columns. The journal is the outbox: it remembers the last event
the store took (table ``runtime_forwarded``), so events committed to the journal but not yet in the
store (a kill -9 between the two, the database briefly down) are forwarded when the journal is next
opened; the store drops re-sent rows by content hash, so a resend never duplicates.
``durability="event"`` forwards each event as it is journaled; ``durability="trial"`` (simulations)
forwards a whole trial, or a whole :meth:`SQLiteRecorder.write_batch`, in one ``add_events`` call.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import socket
import sqlite3
import threading
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

from vaplan._checks import check_choice
from vaplan._urls import redact_url
from vaplan.errors import InputError
from vaplan.model import ROW_COLUMNS

__all__ = [
    "EVENT_COLUMNS",
    "RUNTIME_COLUMNS",
    "TRIAL_COLUMNS",
    "Recorder",
    "MemoryRecorder",
    "SQLiteRecorder",
    "open_recorder",
    "journal_path",
    "is_sqlite_url",
    "sqlite_path",
    "trial_event",
]

#: The trial-event columns, in order (the CSV column names): the trial store's schema.
EVENT_COLUMNS: tuple[str, ...] = ROW_COLUMNS
#: Extra columns the runtime journal keeps per event.
RUNTIME_COLUMNS: tuple[str, ...] = (
    "policy", "attempt", "group_index", "reason", "wall_start", "wall_end", "mono_start", "mono_end",
    "outcome_cost", "failure_cost",
)
TRIAL_COLUMNS: tuple[str, ...] = (
    "trial_id", "task", "policy", "level", "plan", "operator", "condition", "trial_index", "status",
    "result", "cost", "wall_start", "wall_end", "mono_start", "mono_end", "pid", "host", "n_events",
)
_ALL_EVENT = EVENT_COLUMNS + RUNTIME_COLUMNS
_FEATURES = _ALL_EVENT.index("features")

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS runtime_trials (
    trial_id TEXT PRIMARY KEY, task TEXT, policy TEXT, level INTEGER, plan TEXT, operator TEXT,
    condition TEXT, trial_index INTEGER, status TEXT NOT NULL, result TEXT, cost REAL,
    wall_start REAL, wall_end REAL, mono_start REAL, mono_end REAL, pid INTEGER, host TEXT,
    n_events INTEGER DEFAULT 0);
CREATE TABLE IF NOT EXISTS runtime_events (
    seq INTEGER PRIMARY KEY AUTOINCREMENT, {", ".join(f'"{c}"' for c in _ALL_EVENT)});
CREATE INDEX IF NOT EXISTS runtime_events_trial ON runtime_events (trial_id);
CREATE TABLE IF NOT EXISTS runtime_log (
    seq INTEGER PRIMARY KEY AUTOINCREMENT, trial_id TEXT, kind TEXT, wall REAL, mono REAL, payload TEXT);
CREATE TABLE IF NOT EXISTS runtime_forwarded (store TEXT PRIMARY KEY, seq INTEGER NOT NULL);
"""

_log = logging.getLogger("vaplan.runtime.journal")


_EMPTY_AS = {"operator": "", "condition": "", "trial_index": 1, "subtask": "", "next_node": "", "plan": ""}


def trial_event(event: Mapping[str, Any]) -> dict[str, Any]:
    """The trial-store view of a runtime event.

    Parameters
    ----------
    event : Mapping
        An event as the executive records it.

    Returns
    -------
    dict
        Exactly :data:`EVENT_COLUMNS`, missing text as ``""`` (and a missing ``trial_index`` as 1),
        as the trial store expects.
    """
    out = {c: event.get(c) for c in EVENT_COLUMNS}
    for k, v in _EMPTY_AS.items():
        if out[k] is None:
            out[k] = v
    return out


@runtime_checkable
class Recorder(Protocol):
    """Where the executive writes. Implementations: :class:`MemoryRecorder`, :class:`SQLiteRecorder`."""

    def begin_trial(self, trial: Mapping[str, Any]) -> None: ...

    def add_event(self, event: Mapping[str, Any]) -> None: ...

    def end_trial(self, trial_id: str, **fields: Any) -> None: ...

    def log(self, trial_id: str | None, kind: str, payload: Mapping[str, Any], *, wall: float, mono: float) -> None: ...


class MemoryRecorder:
    """Keeps trials, events and log entries in lists (tests, simulation workers, the benchmark)."""

    def __init__(self) -> None:
        self.trials: dict[str, dict[str, Any]] = {}
        self.events: list[Mapping[str, Any]] = []
        self.logs: list[dict[str, Any]] = []

    def begin_trial(self, trial: Mapping[str, Any]) -> None:
        self.trials[trial["trial_id"]] = dict(trial, status="running", n_events=0)

    def add_event(self, event: Mapping[str, Any]) -> None:
        self.events.append(event)  # the executive hands over a fresh dict per event
        self.trials[event["trial_id"]]["n_events"] += 1

    def end_trial(self, trial_id: str, **fields: Any) -> None:
        self.trials[trial_id].update(fields)

    def log(self, trial_id, kind, payload, *, wall, mono) -> None:
        self.logs.append({"trial_id": trial_id, "kind": kind, "wall": wall, "mono": mono, "payload": dict(payload)})

    def close(self) -> None:
        pass


def is_sqlite_url(url: str | os.PathLike) -> bool:
    """True for a plain path or a ``sqlite:///path`` URL (a file the journal can live in)."""
    location = os.fspath(url)
    return "://" not in location or location.startswith("sqlite:///")


def sqlite_path(url: str | os.PathLike) -> str:
    """The file of a ``sqlite:///path`` URL or a plain path."""
    location = os.fspath(url)
    if location.startswith("sqlite:///"):
        return location[len("sqlite:///"):]
    if "://" in location:
        raise InputError("the runtime journal needs a SQLite file (a path or sqlite:///path); for another "
                         "store use open_recorder(url), which journals locally and forwards", source=location)
    return location


def _url_key(url: str) -> str:
    """The store URL as journals name and hash it: every password-bearing part redacted (the user
    info's password dropped, query passwords as ``***``), so neither a password nor its change
    shows."""
    return redact_url(url).replace(":***@", "@", 1)


def journal_path(url: str, *, directory: str | os.PathLike | None = None) -> str:
    """Where :func:`open_recorder` keeps the local journal of a non-SQLite store ``url``.

    A file ``journal-<database>-<hash>.db`` (the hash of the URL without its password, so the same
    store always finds the same journal and can recover it after a crash) in ``directory``, default
    ``$VAPLAN_JOURNAL_DIR`` or ``$XDG_STATE_HOME/vaplan`` (``~/.local/state/vaplan``).
    """
    clean = _url_key(os.fspath(url))
    if directory is None:
        directory = os.environ.get("VAPLAN_JOURNAL_DIR") or os.path.join(
            os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state"), "vaplan")
    name = clean.rsplit("/", 1)[-1].split("?", 1)[0] or "store"
    name = "".join(char if char.isalnum() or char in "-_" else "_" for char in name)[:40]
    digest = hashlib.sha256(clean.encode()).hexdigest()[:12]
    return os.path.join(os.fspath(directory), f"journal-{name}-{digest}.db")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - someone else's live process
        return True
    return True


class SQLiteRecorder:
    """The runtime journal in a SQLite file (WAL mode), tables ``runtime_trials``, ``runtime_events``
    and ``runtime_log``.

    Parameters
    ----------
    path : str or path-like
        The database file (``sqlite:///`` prefix allowed); created if missing.
    durability : {"event", "trial"}
        ``event`` commits each event as it arrives (crash-safe executive); ``trial`` commits at
        :meth:`end_trial`.
    forward : object, optional
        A trial store with ``add_events(list_of_dicts)`` that also receives every event
        in the trial-store columns: each event as it is journaled (``durability="event"``), or one call
        per trial / per :meth:`write_batch` (``"trial"``). Events journaled but not yet forwarded
        (a crash in between, the store unreachable) are sent on the next flush or the next opening.
    recover : bool
        Mark trials left ``running`` by a dead process of this host ``incomplete`` on opening.
    """

    def __init__(self, path: str | os.PathLike, *, durability: str = "event", forward: Any = None,
                 recover: bool = True) -> None:
        check_choice(durability, "durability", ("event", "trial"))
        self.path = sqlite_path(path)
        self.durability = durability
        self.forward = forward
        self._owns_forward = False  # close() closes forward (open_journal opened it)
        self._lock = threading.Lock()
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False, timeout=30.0)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(_SCHEMA)
            self._db.commit()
        except sqlite3.DatabaseError as exc:
            raise InputError(f"cannot open the trial store: {exc}", source=self.path) from exc
        self._host = socket.gethostname()
        self._counts: dict[str, int] = {}
        self._pending: list[tuple[int | None, Mapping[str, Any]]] = []  # journaled (seq), not yet forwarded
        self._tasks: dict[str, Any] = {}  # trial id -> the Task it ran (recorded with its events)
        self.forward_error: str | None = None  # the last forwarding failure (kept for retry)
        self._fkey = hashlib.sha256(_url_key(str(getattr(forward, "url", "store"))).encode()).hexdigest()[:16]
        self.recovered: list[str] = self.recover() if recover else []
        if forward is not None:
            self._resend()

    # -- writing -------------------------------------------------------------------------------
    def bind_task(self, trial_id: str, task: Any) -> None:
        """Say which :class:`~vaplan.model.Task` trial ``trial_id`` runs: the trial store records
        it (name and content hash) with the trial's events, so ``fit``/``compare`` keep trials
        of different tasks apart."""
        if self.forward is not None and task is not None:
            self._tasks[trial_id] = task

    def begin_trial(self, trial: Mapping[str, Any]) -> None:
        row = dict(trial, status="running", pid=os.getpid(), host=self._host, n_events=0)
        cols = [c for c in TRIAL_COLUMNS if c in row]
        with self._lock:
            self._db.execute(
                f"INSERT INTO runtime_trials ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                [row[c] for c in cols])
            self._db.commit()
        self._counts[trial["trial_id"]] = 0

    def add_event(self, event: Mapping[str, Any]) -> None:
        with self._lock:
            seq = self._db.execute(_INSERT_EVENT, _event_values(event)).lastrowid
            if self.durability == "event":
                self._db.commit()
        self._counts[event["trial_id"]] = self._counts.get(event["trial_id"], 0) + 1
        if self.forward is not None:
            self._pending.append((seq, event))
            if self.durability == "event":
                self.flush()

    def end_trial(self, trial_id: str, **fields: Any) -> None:
        fields["n_events"] = self._counts.pop(trial_id, fields.get("n_events", 0))
        cols = [c for c in fields if c in TRIAL_COLUMNS]
        with self._lock:
            self._db.execute(
                f"UPDATE runtime_trials SET {', '.join(f'{c} = ?' for c in cols)} WHERE trial_id = ?",
                [fields[c] for c in cols] + [trial_id])
            self._db.commit()
        if self._pending:
            self.flush()

    # -- forwarding to the trial store ---------------------------------------------------------
    def flush(self) -> bool:
        """Forward the journaled events the store has not taken yet, in one ``add_events`` call.

        Returns False (keeping them for the next flush, message in :attr:`forward_error`) when the
        store refuses or is unreachable: the journal already holds them, so the run goes on.
        The forwarded mark is committed at once (no journal transaction stays open, so other
        writers of a SQLite store are never blocked); a crash before it only re-sends rows the
        store drops by hash.
        """
        if self.forward is None or not self._pending:
            return True
        batch = self._pending
        try:
            self.forward.add_events([trial_event(e) for _, e in batch])
        except Exception as exc:  # noqa: BLE001 - the journal keeps the events; retried later
            self.forward_error = f"{type(exc).__name__}: {exc}".splitlines()[0]
            _log.warning("trial store did not take %d event(s), kept in the journal: %s", len(batch),
                         self.forward_error)
            return False
        self._pending = []
        self.forward_error = None
        self._tag_tasks({e["trial_id"] for _, e in batch})
        with self._lock:
            self._db.execute("INSERT INTO runtime_forwarded (store, seq) VALUES (?, ?) "
                             "ON CONFLICT(store) DO UPDATE SET seq = excluded.seq", (self._fkey, batch[-1][0]))
            self._db.commit()
        return True

    def _tag_tasks(self, trial_ids: set[str]) -> None:
        """Record the bound task of each forwarded trial in the store (``tag_trials``)."""
        tag = getattr(self.forward, "tag_trials", None)
        if tag is None:
            return
        by_task: dict[int, tuple[Any, list[str]]] = {}
        for trial_id in trial_ids:
            task = self._tasks.pop(trial_id, None)  # tagged once, with the trial's first forwarded events
            if task is not None:
                by_task.setdefault(id(task), (task, []))[1].append(trial_id)
        for task, ids in by_task.values():
            try:
                tag(ids, task)
            except Exception as exc:  # noqa: BLE001 - the events are in; only the tag is missing
                _log.warning("trial store did not record the task of %d trial(s): %s", len(ids),
                             f"{type(exc).__name__}: {exc}".splitlines()[0])

    def _resend(self) -> None:
        """On opening: queue and forward every journaled event past the store's mark."""
        with self._lock:
            row = self._db.execute("SELECT seq FROM runtime_forwarded WHERE store = ?", (self._fkey,)).fetchone()
            mark = row[0] if row else 0
            cols = ", ".join(f'"{c}"' for c in _ALL_EVENT)
            rows = self._db.execute(f"SELECT seq, {cols} FROM runtime_events WHERE seq > ? ORDER BY seq",
                                    (mark,)).fetchall()
        if rows:
            self._pending = [(r[0], dict(zip(_ALL_EVENT, r[1:], strict=True))) for r in rows] + self._pending
            self.flush()

    def log(self, trial_id, kind, payload, *, wall, mono) -> None:
        with self._lock:
            self._db.execute("INSERT INTO runtime_log (trial_id, kind, wall, mono, payload) VALUES (?, ?, ?, ?, ?)",
                             (trial_id, kind, wall, mono, json.dumps(dict(payload), default=str)))
            if self.durability == "event":
                self._db.commit()

    def write_batch(self, trials: Sequence[Mapping[str, Any]], events: Iterable[Mapping[str, Any]],
                    logs: Iterable[Mapping[str, Any]] = (), *, task: Any = None) -> None:
        """Write finished trials with their events in one transaction (simulation results) and
        forward the events to the store in one ``add_events`` call (``task``: the Task they ran,
        recorded with them; see :meth:`bind_task`)."""
        events = list(events)
        for t in trials:
            self.bind_task(t["trial_id"], task)
        with self._lock, self._db:
            for t in trials:
                row = dict(t, host=self._host, pid=os.getpid())
                cols = [c for c in TRIAL_COLUMNS if c in row]
                self._db.execute(
                    f"INSERT INTO runtime_trials ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                    [row[c] for c in cols])
            self._db.executemany(_INSERT_EVENT, (_event_values(e) for e in events))
            self._db.executemany(
                "INSERT INTO runtime_log (trial_id, kind, wall, mono, payload) VALUES (?, ?, ?, ?, ?)",
                ((g["trial_id"], g["kind"], g["wall"], g["mono"], json.dumps(g["payload"], default=str)) for g in logs))
            seq1 = self._db.execute("SELECT COALESCE(MAX(seq), 0) FROM runtime_events").fetchone()[0]
        if self.forward is not None and events:
            # seq is AUTOINCREMENT under our lock: the batch took the last len(events) seqs
            self._pending.extend(zip(range(seq1 - len(events) + 1, seq1 + 1), events, strict=True))
            self.flush()

    def recover(self) -> list[str]:
        """Mark ``incomplete`` every trial still ``running`` whose process (on this host) is gone."""
        with self._lock:
            rows = self._db.execute(
                "SELECT trial_id, pid, host FROM runtime_trials WHERE status = 'running'").fetchall()
            dead = [trial_id for trial_id, pid, host in rows
                    if host == self._host and pid is not None and pid != os.getpid() and not _pid_alive(pid)]
            for trial_id in dead:
                n = self._db.execute("SELECT COUNT(*) FROM runtime_events WHERE trial_id = ?", (trial_id,)).fetchone()[0]
                self._db.execute("UPDATE runtime_trials SET status = 'incomplete', n_events = ? WHERE trial_id = ?",
                                 (n, trial_id))
            self._db.commit()
        if dead and self.forward is not None and hasattr(self.forward, "mark_incomplete"):
            for trial_id in dead:
                self.forward.mark_incomplete(trial_id)
        return dead

    # -- reading -------------------------------------------------------------------------------
    def trials(self, *, status: str | None = None) -> list[dict[str, Any]]:
        query = f"SELECT {', '.join(TRIAL_COLUMNS)} FROM runtime_trials"
        args: tuple = ()
        if status is not None:
            query += " WHERE status = ?"
            args = (status,)
        with self._lock:
            rows = self._db.execute(query + " ORDER BY rowid", args).fetchall()
        return [dict(zip(TRIAL_COLUMNS, r, strict=True)) for r in rows]

    def events(self, trial_id: str | None = None) -> list[dict[str, Any]]:
        cols = ", ".join(f'"{c}"' for c in _ALL_EVENT)
        query = f"SELECT {cols} FROM runtime_events"
        args: tuple = ()
        if trial_id is not None:
            query, args = query + " WHERE trial_id = ?", (trial_id,)
        with self._lock:
            rows = self._db.execute(query + " ORDER BY seq", args).fetchall()
        return [dict(zip(_ALL_EVENT, r, strict=True)) for r in rows]

    def logs(self, trial_id: str | None = None) -> list[dict[str, Any]]:
        query = "SELECT trial_id, kind, wall, mono, payload FROM runtime_log"
        args: tuple = ()
        if trial_id is not None:
            query, args = query + " WHERE trial_id = ?", (trial_id,)
        with self._lock:
            rows = self._db.execute(query + " ORDER BY seq", args).fetchall()
        return [{"trial_id": t, "kind": k, "wall": w, "mono": m, "payload": json.loads(p)} for t, k, w, m, p in rows]

    def close(self) -> None:
        """Forward what is pending, commit and close the journal (and a store it opened)."""
        if self._pending:
            self.flush()
        with self._lock:
            self._db.commit()
            self._db.close()
        if self._owns_forward:
            self.forward.close()

    def __enter__(self) -> SQLiteRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_INSERT_EVENT = (f"INSERT INTO runtime_events ({', '.join(f'{chr(34)}{c}{chr(34)}' for c in _ALL_EVENT)}) "
                 f"VALUES ({', '.join('?' * len(_ALL_EVENT))})")


def _event_values(e: Mapping[str, Any]) -> list[Any]:
    vals = [e.get(c) for c in _ALL_EVENT]
    feats = vals[_FEATURES]
    if feats is not None and not isinstance(feats, str):
        vals[_FEATURES] = json.dumps(feats)
    return vals


def open_recorder(url: str | os.PathLike, *, durability: str = "event", forward: bool | Any = True,
                  recover: bool = True, journal: str | os.PathLike | None = None) -> SQLiteRecorder:
    """Record into the trial store at ``url`` (a SQLite path/URL or ``postgresql://...``).

    The crash-safe journal is a local SQLite file: the store's own file when ``url`` is SQLite,
    else ``journal`` or :func:`journal_path` ``(url)``.

    Parameters
    ----------
    url : str or os.PathLike
        The trial store.
    durability : {"event", "trial"}, default "event"
        ``event`` commits each event as it arrives; ``trial`` commits whole trials.
    forward : bool or store, default True
        ``True`` forwards every event to the store (``vaplan.data.open_store``) in the trial-store
        columns; ``False`` journals only (SQLite only); a store object is forwarded to directly.
    recover : bool, default True
        Mark trials left ``running`` by a dead process of this host ``incomplete`` on opening.
    journal : str or os.PathLike, optional
        The journal file for a non-SQLite store.

    Returns
    -------
    SQLiteRecorder
        The recorder (close it when done).

    Examples
    --------
    >>> import tempfile, os
    >>> rec = open_recorder(os.path.join(tempfile.mkdtemp(), "t.db"), forward=False)
    >>> rec.trials()
    []
    """
    location = os.fspath(url)
    sqlite = is_sqlite_url(location)
    if journal is None:
        journal = sqlite_path(location) if sqlite else journal_path(location)
    journal_dir = os.path.dirname(os.path.abspath(os.fspath(journal)))
    if not sqlite and journal_path(location) == os.fspath(journal):
        os.makedirs(journal_dir, exist_ok=True)
    store, owned = None, False
    if forward is True:
        try:
            from vaplan.data import open_store
        except ImportError:
            if not sqlite:
                raise
        else:
            store, owned = open_store(location), True
    elif forward is False and not sqlite:
        raise InputError("forward=False needs a SQLite store: a PostgreSQL store only receives events by "
                         "forwarding", source=redact_url(location))
    elif forward:
        store = forward
    try:
        rec = SQLiteRecorder(journal, durability=durability, forward=store, recover=recover)
    except BaseException:
        if owned and store is not None:
            store.close()
        raise
    rec._owns_forward = owned
    return rec
