"""A study directory's state: the ledger ``DIR/study.db`` beside the trial store ``DIR/trials.db``.

The ledger has one row per *attempt* of a slot (:class:`~vaplan.study.schedule.Slot`): its run id
(the slot's trial id; ``<trial id>~<k>`` for the k-th attempt), operator, phase, plan, level, trial
index, condition and state -- ``running`` while it runs, ``done`` once its trial is in the store,
``interrupted`` when it was cut short (a crash, a closed browser, a stop). Only ``done`` attempts
count: the next trial of an operator is their first slot without one, so a study resumes where it
stopped, and an interrupted attempt stays in the ledger, marked, its events (if any reached the
store) never read. Questionnaire answers and consents are stored beside the attempts.

Fitting between phases (:meth:`Study.fit`): when the data phase is done (every operator's, for the
``pooled`` and ``both`` rules; the operator's own for ``per_operator``) the data attempts' events
are fitted (:func:`vaplan.sim.phases.fit_modules`: local attribution, pooled per subtask and mode)
and the VAP+ ladder of the fitted task gives each validation level's plan; ``DIR/fit.json`` and
``DIR/fitted.yaml`` (``DIR/fitted-<operator>.yaml`` per operator) are written. A protocol with
several conditions is fitted per condition (its own data phase's trials): ``fit.json`` then holds
``{"rule", "conditions": {condition: {"pooled", "operators"}}}`` and the files are
``fitted-<condition>.yaml`` and ``fitted-<condition>-<operator>.yaml``. While a condition's fit waits
for the other operators, an operator goes on with their next condition.
"""

from __future__ import annotations

import json
import os
import sqlite3
import threading
import time
from dataclasses import dataclass
from typing import Any

from vaplan.errors import InputError
from vaplan.study.protocol import Protocol, load_protocol
from vaplan.study.schedule import Slot, schedules

__all__ = ["Study", "open_study", "LEDGER", "STORE", "FIT_FILE", "LOCK_FILE", "NextTrial", "ServeLock"]

LEDGER = "study.db"
STORE = "trials.db"
FIT_FILE = "fit.json"
LOCK_FILE = "serve.lock"

_SCHEMA = """
create table if not exists attempts (
  run_id text primary key, trial_id text not null, attempt integer not null, operator text not null,
  phase text not null, plan text not null, level integer, trial_index integer not null, seq integer not null,
  block text not null, condition text, autonomous text, state text not null, started real, ended real,
  cost real, outcome text);
create table if not exists answers (
  operator text not null, block text not null, form text not null, item text not null, value real not null,
  answered real not null, primary key (operator, block, form, item));
create table if not exists consents (operator text primary key, given real not null);
"""


class _Rows:
    """A statement's rows, read whole (the connection is shared by threads under a lock)."""

    def __init__(self, cur) -> None:
        self.rows = cur.fetchall() if cur.description else []
        self.rowcount = cur.rowcount
        self.description = cur.description

    def __iter__(self):
        return iter(self.rows)

    def fetchone(self):
        return self.rows[0] if self.rows else None


class _Ledger:
    """``study.db``: one SQLite connection, every statement under one lock (the console's page and
    its trial thread share it)."""

    def __init__(self, path: str) -> None:
        self.conn = sqlite3.connect(path, timeout=30, isolation_level=None, check_same_thread=False)
        self.lock = threading.RLock()
        with self.lock:
            self.conn.executescript(_SCHEMA)
            self.conn.execute("pragma journal_mode=wal")

    def execute(self, sql: str, args: tuple = ()) -> _Rows:
        with self.lock:
            return _Rows(self.conn.execute(sql, args))

    def executemany(self, sql: str, rows: list) -> None:
        with self.lock:
            self.conn.executemany(sql, rows)

    def close(self) -> None:
        with self.lock:
            self.conn.close()


@dataclass(frozen=True)
class NextTrial:
    """What an operator does next.

    Attributes
    ----------
    slot : Slot or None
        The next unrun trial (None: the operator is done or must wait).
    waiting : str or None
        Why the operator waits (the fit needs the other operators' data phase).
    questionnaires : tuple of str
        Forms still to answer for the block just finished (asked before the next trial).
    block : str or None
        That block.
    """

    slot: Slot | None
    waiting: str | None = None
    questionnaires: tuple[str, ...] = ()
    block: str | None = None


class Study:
    """An open study directory (use :func:`open_study`).

    Attributes
    ----------
    directory : str
    protocol : Protocol
    slots : dict of str to list of Slot
        Every operator's schedule.
    """

    def __init__(self, directory: str, protocol: Protocol) -> None:
        self.directory = directory
        self.protocol = protocol
        self.slots = schedules(protocol)
        self._by_id = {s.trial_id: s for ss in self.slots.values() for s in ss}
        self.db = _Ledger(os.path.join(directory, LEDGER))

    # -- files --------------------------------------------------------------------------------------
    def path(self, name: str) -> str:
        """``DIR/name``."""
        return os.path.join(self.directory, name)

    def close(self) -> None:
        """Close the ledger."""
        self.db.close()

    def __enter__(self) -> Study:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- attempts -----------------------------------------------------------------------------------
    def done(self) -> dict[str, dict]:
        """The ``done`` attempts by trial id (the last one when a slot was somehow done twice)."""
        cur = self.db.execute("select run_id, trial_id, cost, outcome, ended from attempts where state = 'done' "
                              "order by rowid")
        return {r[1]: {"run_id": r[0], "cost": r[2], "outcome": r[3], "ended": r[4]} for r in cur}

    def attempts(self) -> list[dict]:
        """Every attempt, in the order they were begun."""
        cur = self.db.execute("select * from attempts order by rowid")
        names = [d[0] for d in cur.description or ()]
        return [dict(zip(names, r, strict=True)) for r in cur]

    def interrupt_running(self) -> int:
        """Mark every ``running`` attempt ``interrupted`` (a session that did not end); how many."""
        return self.db.execute("update attempts set state = 'interrupted', ended = ? where state = 'running'",
                               (time.time(),)).rowcount

    def begin(self, slot: Slot, autonomous: tuple[str, ...] | None = None) -> str:
        """Open an attempt of ``slot``; its run id (the trial id the store records).

        An earlier ``running`` attempt of the slot is marked ``interrupted``; a slot already done is
        refused.
        """
        if slot.trial_id in self.done():
            raise InputError(f"trial {slot.trial_id} is already done", place=slot.operator)
        self.db.execute("update attempts set state = 'interrupted', ended = ? where trial_id = ? and "
                        "state = 'running'", (time.time(), slot.trial_id))
        k = self.db.execute("select count(*) from attempts where trial_id = ?", (slot.trial_id,)).fetchone()[0] + 1
        run_id = slot.trial_id if k == 1 else f"{slot.trial_id}~{k}"
        self.db.execute("insert into attempts (run_id, trial_id, attempt, operator, phase, plan, level, "
                        "trial_index, seq, block, condition, autonomous, state, started) values "
                        "(?,?,?,?,?,?,?,?,?,?,?,?, 'running', ?)",
                        (run_id, slot.trial_id, k, slot.operator, slot.phase, slot.plan, slot.level,
                         slot.trial_index, slot.seq, slot.block, self.condition_of(slot),
                         None if autonomous is None else ",".join(autonomous), time.time()))
        return run_id

    def condition_of(self, slot: Slot) -> str:
        """The condition ``slot`` runs under (recorded with its trial)."""
        return slot.condition or self.protocol.condition

    def finish(self, run_id: str, *, cost: float, outcome: str) -> None:
        """Mark the attempt ``done`` (its trial is in the store) with its cost and outcome; an
        outcome ``stopped`` (the experimenter stopped it) marks it ``interrupted`` instead."""
        state = "interrupted" if outcome == "stopped" else "done"
        n = self.db.execute("update attempts set state = ?, ended = ?, cost = ?, outcome = ? where run_id = ? "
                            "and state = 'running'", (state, time.time(), float(cost), outcome, run_id)).rowcount
        if n != 1:
            raise InputError(f"attempt {run_id} is not running", place="ledger")

    def interrupt(self, run_id: str) -> None:
        """Mark the running attempt ``run_id`` ``interrupted``."""
        self.db.execute("update attempts set state = 'interrupted', ended = ? where run_id = ? and "
                        "state = 'running'", (time.time(), run_id))

    # -- answers and consent ------------------------------------------------------------------------
    def sign_in(self, operator: str, *, consent: bool) -> None:
        """Sign ``operator`` in; refused for an unknown id or, when the protocol requires it, without consent."""
        if operator not in self.protocol.operators:
            raise InputError(f"unknown operator {operator!r} (the protocol's are "
                             f"{', '.join(self.protocol.operators)})", place="operator")
        if self.protocol.consent and not consent and not self.consented(operator):
            raise InputError("the protocol requires the operator's consent", place="consent")
        if consent and not self.consented(operator):
            self.db.execute("insert into consents values (?, ?)", (operator, time.time()))

    def consented(self, operator: str) -> bool:
        """Whether ``operator`` gave consent."""
        return self.db.execute("select 1 from consents where operator = ?", (operator,)).fetchone() is not None

    def answer(self, operator: str, block: str, form: str, values: dict[str, float]) -> None:
        """Store one questionnaire's answers (``values``: item -> number), replacing earlier ones."""
        from vaplan.study.questionnaires import check_answers

        values = check_answers(self.protocol, form, values)
        now = time.time()
        self.db.executemany("insert or replace into answers values (?,?,?,?,?,?)",
                            [(operator, block, form, k, float(v), now) for k, v in values.items()])

    def answers(self) -> list[dict]:
        """Every stored answer: ``operator``, ``block``, ``form``, ``item``, ``value``, ``answered``."""
        cur = self.db.execute("select operator, block, form, item, value, answered from answers "
                              "order by operator, block, form, item")
        return [dict(zip(("operator", "block", "form", "item", "value", "answered"), r, strict=True)) for r in cur]

    def answered(self, operator: str, block: str, form: str) -> bool:
        """Whether the form was answered for the block."""
        return self.db.execute("select 1 from answers where operator = ? and block = ? and form = ?",
                               (operator, block, form)).fetchone() is not None

    # -- where an operator is ---------------------------------------------------------------------
    def next_trial(self, operator: str) -> NextTrial:
        """The operator's next step: questionnaires owed, the next unrun slot, or why they wait."""
        done = self.done()
        slots = self.slots[operator]
        phases = {p.name: p for p in self.protocol.phases}
        waiting: str | None = None
        blocked: set[str | None] = set()  # conditions whose fit waits: their later slots wait too
        for s in slots:
            if s.trial_id in done:
                if s.last_of_block:
                    owed = tuple(q for q in phases[s.phase].questionnaires if not self.answered(operator, s.block, q))
                    if owed:
                        return NextTrial(None, questionnaires=owed, block=s.block)
                continue
            if s.condition in blocked:
                continue
            if s.phase == "validation" and self.fit_for(operator, s.condition) is None:
                why = self._fit_waits(operator, s.condition)
                if why is None:
                    self.fit()
                else:
                    waiting = waiting or why
                    blocked.add(s.condition)
                    continue
            return NextTrial(s)
        return NextTrial(None, waiting=waiting)

    def _fit_waits(self, operator: str, condition: str | None = None) -> str | None:
        """Why the fit for ``operator`` (under ``condition``) cannot be made yet (None: it can)."""
        done = self.done()
        ops = [operator] if self.protocol.fit == "per_operator" else list(self.protocol.operators)
        cond = self._cond(condition)
        left = [op for op in ops if any(s.phase == "data" and s.trial_id not in done and s.condition == cond
                                        for s in self.slots[op])]
        if left:
            where = f" under {cond}" if len(self.protocol.conditions) > 1 else ""
            return f"the fit waits for the data phase of {', '.join(left)}{where}"
        return None

    def _cond(self, condition: str | None) -> str:
        """``condition``, or the protocol's first."""
        return condition if condition is not None else self.protocol.conditions[0]

    def status(self) -> dict:
        """``{"complete": bool, "operators": [{"id", "trials_done", "trials_planned"}, ...]}``."""
        done = self.done()
        ops = [{"id": op, "trials_done": sum(s.trial_id in done for s in ss), "trials_planned": len(ss)}
               for op, ss in self.slots.items()]
        return {"complete": all(o["trials_done"] == o["trials_planned"] for o in ops), "operators": ops}

    # -- fitting between phases -------------------------------------------------------------------
    def data_events(self, operators=None, condition: str | None = None):
        """The events of the done data attempts (of ``operators``, default all; of ``condition``,
        default every one) from the store."""
        return self.events(phase="data", operators=operators, condition=condition)

    def events(self, *, phase: str | None = None, operators=None, condition: str | None = None):
        """The store's events of the done attempts (of a phase, of operators, of a condition), in store order."""
        import pyarrow as pa
        import pyarrow.compute as pc

        from vaplan.data import open_store

        want = {d["run_id"] for tid, d in self.done().items()
                if (phase is None or self._by_id[tid].phase == phase)
                and (operators is None or self._by_id[tid].operator in operators)
                and (condition is None or self._by_id[tid].condition == condition)}
        if not os.path.exists(self.path(STORE)):
            from vaplan.data.schema import arrow_schema

            return arrow_schema().empty_table()
        ev = self._all_events(open_store)
        return ev.filter(pc.is_in(ev.column("trial_id"), value_set=pa.array(sorted(want), pa.string())))

    def _all_events(self, open_store):
        """Every event of the store, read again only when the store's files changed (a report asks
        for many subsets)."""
        key = tuple((os.stat(p).st_mtime_ns, os.stat(p).st_size) if os.path.exists(p) else None
                    for p in (self.path(STORE), self.path(STORE) + "-wal"))
        got = getattr(self, "_events_cache", None)
        if got is not None and got[0] == key:
            return got[1]
        with open_store(self.path(STORE), create=False) as st:
            ev = st.events()
        self._events_cache = (key, ev)
        return ev

    def fit_for(self, operator: str, condition: str | None = None) -> dict | None:
        """The fit pricing ``operator``'s validation levels under ``condition`` (default the first;
        None before it is made): ``levels`` (per level ``level``, ``autonomous``, ``expected_cost``),
        ``optimal_level``, ``task`` (the fitted task's file)."""
        doc = self.fit_section(condition)
        if doc is None:
            return None
        if self.protocol.fit == "per_operator":
            return (doc.get("operators") or {}).get(operator)
        return doc.get("pooled")

    def fit_section(self, condition: str | None = None) -> dict | None:
        """The part of ``fit.json`` of ``condition`` (``pooled``, ``operators``); None before any fit."""
        doc = self._fit_doc()
        if doc is None or len(self.protocol.conditions) == 1:
            return doc
        return (doc.get("conditions") or {}).get(self._cond(condition))

    def _fit_doc(self) -> dict | None:
        try:
            with open(self.path(FIT_FILE), encoding="utf-8") as fh:
                return json.load(fh)
        except FileNotFoundError:
            return None

    def fit(self) -> dict:
        """Fit what the data phase has so far and write ``fit.json`` / ``fitted*.yaml`` (see the module
        docstring); the fit document."""
        from vaplan._files import atomic_write

        doc: dict[str, Any] = {"rule": self.protocol.fit, "fitted_at": time.time()}
        conds = self.protocol.conditions
        if len(conds) == 1:
            doc.update(self._fit_condition(conds[0], self._fit_doc() or {}, ""))
        else:
            old = (self._fit_doc() or {}).get("conditions") or {}
            doc["conditions"] = {c: self._fit_condition(c, old.get(c) or {}, f"{c}-") for c in conds}
        atomic_write(self.path(FIT_FILE), json.dumps(doc, indent=2, default=float))
        return doc

    def _fit_condition(self, condition: str, old: dict, prefix: str) -> dict:
        """One condition's ``pooled`` and ``operators`` fits (those made before are kept)."""
        import vaplan
        from vaplan.sim.phases import fit_modules

        task = self.protocol.task

        def one(ops, name):
            ev = self.data_events(ops, condition)
            fitted, pooled, table = fit_modules(task, ev)
            ladder = vaplan.levels(fitted)
            where = f" under {condition}" if prefix else ""
            vaplan.write_task(fitted, self.path(name), header=f"Fitted from the study's data phase{where} "
                                                              f"({len(ops)} operator(s): {', '.join(ops)})")
            return {"task": name, "optimal_level": ladder.optimal_level, "trials": len(set(ev.column("trial_id")
                                                                                           .to_pylist())),
                    "levels": [{"level": lv.level, "autonomous": list(lv.autonomous),
                                "expected_cost": lv.expected_cost} for lv in ladder.levels],
                    "modules": {f"{s}/{m}": v for (s, m), v in pooled.items()}}

        rule = self.protocol.fit
        done = self.done()
        out: dict[str, Any] = {}
        # a fit once made keeps pricing the validation it started (more data does not move its levels)
        if rule in ("pooled", "both"):
            out["pooled"] = old.get("pooled")
            if out["pooled"] is None and self._fit_waits(self.protocol.operators[0], condition) is None:
                out["pooled"] = one(list(self.protocol.operators), f"fitted{'-' + condition if prefix else ''}.yaml")
        out["operators"] = dict(old.get("operators") or {})
        if rule in ("per_operator", "both"):
            for op in self.protocol.operators:
                if op not in out["operators"] and all(s.trial_id in done for s in self.slots[op]
                                                      if s.phase == "data" and s.condition == condition):
                    out["operators"][op] = one([op], f"fitted-{prefix}{op}.yaml")
        return out

    def validation_task(self, operator: str, condition: str | None = None):
        """The fitted task the operator's validation trials under ``condition`` run (its levels' plans)."""
        from vaplan.model import load_task

        f = self.fit_for(operator, condition)
        if f is None:
            why = self._fit_waits(operator, condition) or "run vaplan study fit"
            raise InputError(f"no fit yet for {operator}: {why}", place="validation")
        return load_task(self.path(f["task"]))

    def trial_spec(self, slot: Slot) -> tuple[Any, tuple, tuple[str, ...]]:
        """What ``slot`` runs: ``(task, policy spec, autonomous subtasks)`` -- the protocol's task and
        the plan's fixed subtasks, or the fitted task and ``("level", k)``."""
        if slot.phase == "validation":
            task = self.validation_task(slot.operator, slot.condition)
            f = self.fit_for(slot.operator, slot.condition)
            assert f is not None
            auto = tuple(f["levels"][slot.level]["autonomous"])
            return task, ("level", slot.level), auto
        auto = self.protocol.plans[slot.plan]
        return self.protocol.task, ("plan", auto), auto


class ServeLock:
    """The lock that lets one server run a study directory at a time: an exclusive ``flock`` on
    ``DIR/serve.lock`` (which holds the holder's process id), held until :meth:`release` or the
    process ends -- the kernel drops the lock of a killed server, so a stale lock file is taken
    over by the next server.

    Parameters
    ----------
    directory : path
        The study directory.

    Raises
    ------
    vaplan.errors.InputError
        When another process holds the lock (the message names its process id).
    """

    def __init__(self, directory: str | os.PathLike) -> None:
        import fcntl

        self.path = os.path.join(os.fspath(directory), LOCK_FILE)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 32).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise InputError(f"another vaplan serve runs this study (pid {holder}); stop it first",
                             source=os.fspath(directory), place="--study") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        self.fd: int | None = fd

    def release(self) -> None:
        """Drop the lock (the file stays; it is free)."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def open_study(directory: str | os.PathLike) -> Study:
    """Open the study in ``directory`` (its ``study.yaml`` validated).

    Parameters
    ----------
    directory : path

    Returns
    -------
    Study
    """
    d = os.fspath(directory)
    return Study(d, load_protocol(d))
