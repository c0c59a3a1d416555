"""Recording into the store: SQLite journal, forwarding to the trial store, crash safety (kill -9)."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest

import vaplan
from support import wait_until
from vaplan.errors import InputError
from vaplan.runtime import (
    EVENT_COLUMNS,
    Executive,
    FixedPlan,
    SQLiteRecorder,
    Success,
    open_recorder,
    trial_event,
)

CHAIN = pathlib.Path(__file__).with_name("toy_chain.yaml").read_text()


def test_sqlite_journal_and_trial_store(tmp_path):
    db = tmp_path / "trials.db"
    task = vaplan.loads_task(CHAIN)
    rec = open_recorder(db)
    ex = Executive(task, FixedPlan(["P1", "P3"], level=2), recorder=rec)
    ex.register("P1", autonomous=lambda c: Success("b", 2.0))
    ex.register("P2", manual=lambda c: Success("c", 6.0))
    ex.register("P3", autonomous=lambda c: Success("g", 1.0))
    r = ex.run_trial(trial_id="t1", operator_id="ana", condition="lab", trial_index=3)
    rec.close()
    with SQLiteRecorder(db) as back:
        (t,) = back.trials()
        assert t["trial_id"] == "t1" and t["status"] == "finished" and t["result"] == "success"
        assert t["level"] == 2 and t["plan"] == "P1,P3" and t["policy"] == "fixed" and t["n_events"] == 3
        assert t["cost"] == pytest.approx(r.cost)
        evs = back.events("t1")
        assert [e["node"] for e in evs] == ["a", "b", "c"]
        assert all(e["mono_end"] >= e["mono_start"] for e in evs)
    from vaplan.data import open_store

    store = open_store(str(db))
    table = store.events(where={"trial_id": "t1"}).to_pylist()
    store.close()
    assert [row["node"] for row in table] == ["a", "b", "c"]
    assert table[0]["operator"] == "ana" and table[0]["level"] == 2 and table[0]["plan"] == "P1,P3"
    assert table[1]["mode"] == "manual" and table[1]["end"] - table[1]["start"] == pytest.approx(6.0)


def test_trial_event_is_exactly_the_issue3_schema():
    e = trial_event({"trial_id": "x", "node": "a", "mode": "fixed", "start": 0, "end": 1, "result": "success",
                     "policy": "fixed", "mono_start": 1.0})
    assert tuple(e) == EVENT_COLUMNS
    assert e["operator"] == "" and e["trial_index"] == 1


def test_bad_store_urls(tmp_path):
    with pytest.raises(InputError, match="needs a SQLite file"):
        SQLiteRecorder("postgresql://nobody@localhost/x")
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not a database" * 100)
    with pytest.raises(InputError, match="cannot open the trial store"):
        SQLiteRecorder(junk)


VICTIM = textwrap.dedent('''
    import sys, time, vaplan
    from vaplan.runtime import Executive, FixedPlan, Success, open_recorder
    task = vaplan.loads_task(sys.argv[2])
    ex = Executive(task, FixedPlan(["P1", "P2", "P3"]), recorder=open_recorder(sys.argv[1]))
    ex.register("P1", autonomous=lambda c: Success("b", 1.0))
    ex.register("P2", autonomous=lambda c: Success("c", 1.0))
    def hang(c):
        print("HANG", flush=True)
        time.sleep(60)
    mode = sys.argv[3]
    if mode == "hang":
        ex.run_trial(trial_id="before")  # finished normally ...
        ex.register("P3", autonomous=hang)
        ex.run_trial(trial_id="victim")  # ... then killed in its third module
    else:
        ex.register("P3", autonomous=lambda c: Success("g", 0.5))
        print("GO", flush=True)
        i = 0
        while True:
            i += 1
            ex.run_trial(trial_id=f"loop-{i}")
''')


def _spawn(tmp_path, mode):
    script = tmp_path / "victim.py"
    script.write_text(VICTIM)
    return subprocess.Popen([sys.executable, str(script), str(tmp_path / "t.db"), CHAIN, mode],
                            stdout=subprocess.PIPE, text=True)


def test_kill_9_mid_module_marks_trial_incomplete(tmp_path):
    with _spawn(tmp_path, "hang") as proc:
        try:
            assert proc.stdout.readline().strip() == "HANG"
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        finally:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    rec = open_recorder(tmp_path / "t.db")
    assert rec.recovered == ["victim"]
    status = {t["trial_id"]: t["status"] for t in rec.trials()}
    assert status == {"before": "finished", "victim": "incomplete"}
    evs = rec.events("victim")
    assert [(e["node"], e["result"]) for e in evs] == [("a", "success"), ("b", "success")]
    assert rec.trials(status="incomplete")[0]["n_events"] == 2
    rec.close()
    again = open_recorder(tmp_path / "t.db")
    assert again.recovered == []  # only once
    again.close()
    from vaplan.data import open_store

    store = open_store(str(tmp_path / "t.db"))
    assert store.count(where={"trial_id": "victim"}) == 2
    store.close()


def _finished_count(db) -> int:
    import sqlite3

    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1)
        try:
            return con.execute("SELECT count(*) FROM runtime_trials WHERE status = 'finished'").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_kill_9_at_an_arbitrary_moment_loses_no_completed_event(tmp_path):
    with _spawn(tmp_path, "loop") as proc:
        try:
            assert proc.stdout.readline().strip() == "GO"
            # a few trials done, however slow the machine; then kill at an arbitrary point of the next
            wait_until(lambda: _finished_count(tmp_path / "t.db") >= 3, timeout=60, interval=0.05,
                       what="three finished trials")
            time.sleep(0.137)  # not a synchronisation: lands the kill somewhere inside a trial
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        finally:
            proc.kill()
    rec = open_recorder(tmp_path / "t.db")
    trials = rec.trials()
    finished = [t for t in trials if t["status"] == "finished"]
    assert len(finished) >= 3
    assert all(t["status"] in ("finished", "incomplete") for t in trials)
    assert sum(t["status"] == "incomplete" for t in trials) <= 1
    for t in finished:
        evs = rec.events(t["trial_id"])
        assert len(evs) == t["n_events"] == 3
    for t in trials:
        if t["status"] == "incomplete":
            # killed after its last event but before it was marked finished: all events kept
            assert t["n_events"] == len(rec.events(t["trial_id"])) <= 3
    rec.close()
