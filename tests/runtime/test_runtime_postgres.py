"""Recording into a PostgreSQL trial store: local journal, forwarding, resend, kill -9, batching."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from test_runtime_journal import CHAIN, VICTIM

import vaplan
from support import require_module
from vaplan.errors import InputError
from vaplan.runtime import Executive, FixedPlan, SQLiteRecorder, Success, open_recorder
from vaplan.runtime.journal import journal_path

require_module("psycopg")


def _count(url, **where):
    from vaplan.data import open_store

    with open_store(url) as st:
        return st.count(where=where or None)


def _executive(task, rec):
    ex = Executive(task, FixedPlan(["P1", "P3"], level=2), recorder=rec)
    ex.register("P1", autonomous=lambda c: Success("b", 2.0))
    ex.register("P2", manual=lambda c: Success("c", 6.0))
    ex.register("P3", autonomous=lambda c: Success("g", 1.0))
    return ex


def test_postgres_store_gets_every_event_and_journal_is_local(fresh_postgres, tmp_path, monkeypatch):
    url = fresh_postgres("rt_live")
    monkeypatch.setenv("VAPLAN_JOURNAL_DIR", str(tmp_path / "j"))
    task = vaplan.loads_task(CHAIN)
    rec = open_recorder(url)
    assert rec.path == journal_path(url) and rec.path.startswith(str(tmp_path / "j"))
    ex = _executive(task, rec)
    ex.run_trial(trial_id="t1", operator_id="ana", condition="lab", trial_index=3)
    assert _count(url) == 3  # forwarded as each event completed, before the trial ended
    rec.close()
    from vaplan.data import open_store

    with open_store(url) as st:
        rows = st.events(where={"trial_id": "t1"}).to_pylist()
    assert [r["node"] for r in rows] == ["a", "b", "c"]
    assert rows[0]["operator"] == "ana" and rows[0]["level"] == 2 and rows[0]["plan"] == "P1,P3"
    assert rows[1]["mode"] == "manual" and rows[1]["end"] - rows[1]["start"] == pytest.approx(6.0)
    # the password never lands in the journal's file name
    assert "secret" not in journal_path("postgresql://u:secret@h/db")
    assert journal_path("postgresql://u:secret@h/db") == journal_path("postgresql://u:other@h/db")
    with pytest.raises(InputError, match="only receives events by forwarding"):
        open_recorder(url, forward=False)


def test_journaled_but_unforwarded_events_are_sent_on_opening(fresh_postgres, tmp_path):
    url = fresh_postgres("rt_resend")
    task = vaplan.loads_task(CHAIN)
    journal = tmp_path / "journal.db"
    with SQLiteRecorder(journal) as only_journal:  # as after a crash between journal and store
        ex = _executive(task, only_journal)
        for i in range(4):
            ex.run_trial(trial_id=f"r{i}")
    assert _count(url) == 0
    rec = open_recorder(url, journal=journal)
    assert _count(url) == 12 and rec.forward_error is None
    ex = _executive(task, rec)
    ex.run_trial(trial_id="r9")
    rec.close()
    again = open_recorder(url, journal=journal)  # nothing past the mark: nothing re-sent
    again.close()
    assert _count(url) == 15


def test_simulated_trials_forward_one_batch_per_trial(fresh_postgres, tmp_path):
    url = fresh_postgres("rt_batch")
    from vaplan.data import open_store

    store = open_store(url)
    calls = []
    real = store.add_events

    def counting(events, **kw):
        events = list(events)
        calls.append(len(events))
        return real(events, **kw)

    store.add_events = counting
    task = vaplan.loads_task(CHAIN)
    rec = open_recorder(url, journal=tmp_path / "j.db", durability="trial", forward=store)
    ex = _executive(task, rec)
    for i in range(5):
        ex.run_trial(trial_id=f"s{i}")
    assert calls == [3] * 5
    rec.write_batch([{"trial_id": "w", "status": "finished"}],
                    [dict(e, trial_id="w") for e in rec.events("s0")], [])
    assert calls == [3] * 5 + [3]
    rec.close()
    store.close()
    assert _count(url) == 18


def test_kill_9_mid_module_with_a_postgres_store(fresh_postgres, tmp_path):
    url = fresh_postgres("rt_kill")
    env = {**os.environ, "VAPLAN_JOURNAL_DIR": str(tmp_path / "j")}
    script = tmp_path / "victim.py"
    script.write_text(VICTIM)
    with subprocess.Popen([sys.executable, str(script), url, CHAIN, "hang"], stdout=subprocess.PIPE, text=True,
                          env=env) as proc:
        try:
            assert proc.stdout.readline().strip() == "HANG"
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        finally:
            proc.kill()
    assert _count(url, trial_id="victim") == 2 and _count(url, trial_id="before") == 3
    rec = open_recorder(url, journal=journal_path(url, directory=tmp_path / "j"))
    assert rec.recovered == ["victim"]
    assert {t["trial_id"]: t["status"] for t in rec.trials()} == {"before": "finished", "victim": "incomplete"}
    rec.close()
    assert _count(url) == 5
