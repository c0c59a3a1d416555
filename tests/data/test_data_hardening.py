"""Trial data a script can rely on: numbers past int64, concurrent imports, secrets in messages,
``--strict``, group file names, commands that have nothing to work on, and trials that know their
task (through the CLI and the Python API, on real SQLite stores)."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import threading

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import vaplan
from vaplan.cli import main
from vaplan.data import fit, open_store, synth
from vaplan.data.store import SCHEMA_VERSION
from vaplan.errors import InputError

HEADER = "trial_id,operator,condition,trial_index,node,subtask,mode,start,end,result,next_node,level"
BIG = "9" * 20  # past int64
HUGE = "9" * 5000


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(code, err):
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def _rows(lines):
    return "\n".join([HEADER, *lines]) + "\n"


# -- numbers past int64 ------------------------------------------------------------------------------
def test_csv_integers_past_int64_are_rejected_with_a_reason(capsys, tmp_path, chain_path):
    f = tmp_path / "big.csv"
    f.write_text(_rows([f"t1,ana,c,{BIG},a,A,manual,0,1,success,b,1",
                        f"t2,ana,c,1,a,A,manual,0,1,success,b,{BIG}",
                        f"t3,ana,c,1,a,A,manual,0,1,success,b,{HUGE}",
                        "t4,ana,c,9223372036854775807,a,A,manual,0,1,success,b,1"]))
    code, out, err = run(capsys, "trials", "import", f, "--store", tmp_path / "s.db", "--task", chain_path,
                         "--json")
    assert code == 0, err
    s = json.loads(out)["imports"][0]
    assert s["added"] == 1 and s["rejected"] == 3
    reasons = {r["row"]: r["reason"] for r in s["rejects"]}
    assert "trial_index" in reasons[1] and "64-bit" in reasons[1]
    assert "level" in reasons[2] and "64-bit" in reasons[2]
    assert len(reasons[3]) < 200  # a 5,000-digit number is not echoed whole


def test_jsonl_and_parquet_integers_past_int64(capsys, tmp_path, chain_path):
    base = {"trial_id": "t", "operator": "ana", "condition": "c", "node": "a", "subtask": "A", "mode": "manual", "start": 0,
            "end": 1, "result": "success", "next_node": "b", "trial_index": 1}
    f = tmp_path / "big.jsonl"
    f.write_text("\n".join(json.dumps({**base, "trial_id": f"t{i}", **kv}) for i, kv in
                           enumerate([{"trial_index": int(BIG)}, {"level": -int(BIG)}, {}])) + "\n")
    code, out, err = run(capsys, "trials", "import", f, "--store", tmp_path / "s.db", "--json")
    s = json.loads(out)["imports"][0]
    assert code == 0 and s["added"] == 1 and s["rejected"] == 2, (out, err)
    p = tmp_path / "big.parquet"
    tb = pa.table({k: [v, v] for k, v in base.items() if k != "trial_index"})
    tb = tb.append_column("trial_index", pa.array([1, 2**63 + 5], pa.uint64()))
    tb = tb.set_column(0, "trial_id", pa.array(["p1", "p2"]))
    pq.write_table(tb, p)
    code, out, err = run(capsys, "trials", "import", p, "--store", tmp_path / "s.db", "--json")
    s = json.loads(out)["imports"][0]
    assert code == 0 and s["added"] == 1 and s["rejected"] == 1, (out, err)
    assert "64-bit" in s["rejects"][0]["reason"]


@pytest.mark.parametrize("value", [BIG, HUGE, "-" + BIG, "x1"])
def test_where_past_int64_is_one_line(capsys, tmp_path, value):
    db = tmp_path / "s.db"
    open_store(db).close()
    code, _, err = run(capsys, "trials", "export", "--store", db, "-o", tmp_path / "x.csv", "--where",
                       f"level={value}")
    one_line(code, err)
    assert len(err) < 300
    assert not (tmp_path / "x.csv").exists()


# -- --strict, concurrent imports ----------------------------------------------------------------------
def test_strict_failure_exits_2(capsys, tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text(_rows(["t1,ana,c,1,a,A,teleop,0,1,success,b,1", "t2,ana,c,1,a,A,manual,0,1,success,b,1"]))
    code, out, err = run(capsys, "trials", "import", f, "--store", tmp_path / "s.db", "--strict")
    assert code == 2 and "--strict" in err and "1 row(s) rejected" in err and "Traceback" not in err
    st = open_store(tmp_path / "s.db")
    assert st.count() == 0 and st.imports() == [] and st.rejects() == []  # all or nothing
    st.close()


def test_concurrent_import_waits_for_the_writer(tmp_path, chain_task):
    db = tmp_path / "s.db"
    open_store(db).close()
    csv = tmp_path / "t.csv"
    csv.write_text(_rows(["t1,ana,c,1,a,A,manual,0,1,success,b,1"]))
    holder = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN IMMEDIATE")  # another import holds the write lock
    threading.Timer(1.5, lambda: holder.execute("COMMIT")).start()
    p = subprocess.run([sys.executable, "-m", "vaplan", "trials", "import", str(csv), "--store", str(db)],
                       capture_output=True, text=True, timeout=120)
    holder.close()
    assert p.returncode == 0, p.stderr
    assert open_store(db).count() == 1


def test_concurrent_import_past_the_timeout_is_one_line(tmp_path, chain_task):
    db = tmp_path / "s.db"
    open_store(db).close()
    holder = sqlite3.connect(db, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        st = open_store(db, busy_timeout=0.2)
        with st.engine.connect() as con:  # the writer waits 0.2 s for the lock, not the default minute
            assert con.exec_driver_sql("PRAGMA busy_timeout").scalar() == 200
        with pytest.raises(InputError, match="locked") as info:
            st.add_events([{"trial_id": "t", "node": "a", "subtask": "A", "mode": "manual", "start": 0,
                            "end": 1, "result": "success", "next_node": "b"}], task=chain_task)
        assert "\n" not in str(info.value)
        st.close()
    finally:
        holder.execute("ROLLBACK")
        holder.close()


# -- secrets -------------------------------------------------------------------------------------------
def test_database_urls_never_show_their_password(capsys, tmp_path, chain_path):
    url = "postgresql://ana:s3cr3t-pw@127.0.0.1:1/trials"  # nothing listens on port 1
    with pytest.raises(InputError) as info:
        open_store(url)
    assert "s3cr3t-pw" not in str(info.value) and "ana:***@127.0.0.1" in str(info.value)
    code, out, err = run(capsys, "fit", chain_path, "--store", url, "-o", tmp_path / "f.yaml")
    assert code == 2 and "s3cr3t-pw" not in out + err
    from vaplan.data.store import redact_url

    assert redact_url("postgresql://u:p%40ss@h/db") == "postgresql://u:***@h/db"
    assert redact_url("x", "a p@ss b") == "a p@ss b"
    assert redact_url("postgresql://u:p%40ss@h/db", "auth p@ss failed") == "auth *** failed"


# -- fit --by, empty inputs ------------------------------------------------------------------------------
def test_fit_by_group_names_never_collide(capsys, tmp_path, chain_task, chain_path):
    db = tmp_path / "s.db"
    names = ["op 1", "op_1", "op/1", "../up", "x" * 300]
    st = open_store(db)
    st.add_table(synth(chain_task, trials=10 * len(names), operators=len(names), seed=1, operator_names=names))
    st.close()
    out = tmp_path / "groups"
    code, stdout, err = run(capsys, "fit", chain_path, "--store", db, "--by", "operator", "-o", out, "--json",
                            "--min-n", "0")
    assert code == 0, err
    files = json.loads(stdout)["files"]
    assert len(set(files.values())) == len(files) == len(names) + 1
    for path in files.values():
        assert os.path.dirname(os.path.abspath(path)) == str(out) and len(os.path.basename(path)) <= 255
        assert os.path.exists(path)


def test_fit_and_compare_with_nothing_to_work_on_are_errors(capsys, tmp_path, chain_task, chain_path):
    db = tmp_path / "s.db"
    st = open_store(db)
    st.add_table(synth(chain_task, trials=20, seed=1))  # no levels recorded
    st.close()
    code, _, err = run(capsys, "fit", chain_path, "--store", db, "--where", "operator=nobody", "-o",
                       tmp_path / "f.yaml")
    one_line(code, err)
    assert "operator=nobody" in err and not (tmp_path / "f.yaml").exists()
    code, out, err = run(capsys, "compare", chain_path, "--store", db)
    one_line(code, err)
    assert "level" in err


# -- trials that know their task ---------------------------------------------------------------------
OTHER = """
format: vaplan/1
name: other task
start: a
subtasks: {A: only}
nodes:
  a: {subtask: A, autonomous: {cost: 1, next: [{to: b, p: 0.5}], failure_cost: 10},
      manual: {cost: 9, next: [{to: b, p: 0.9}], failure_cost: 10}}
  b: {fixed: {cost: 1, next: [{to: G, p: 1}]}}
  G: {goal: true}
"""


def test_trials_record_their_task_and_commands_use_only_theirs(capsys, tmp_path, chain_task, chain_path):
    other = vaplan.loads_task(OTHER, source="other.yaml")
    db = tmp_path / "s.db"
    mine = synth(chain_task, trials=40, seed=1, levels="all", trial_prefix="mine-")
    theirs = synth(other, trials=40, seed=2, levels="all", trial_prefix="theirs-")
    st = open_store(db)
    st.add_table(mine, task=chain_task)
    st.add_table(theirs, task=other)
    pairs = st.trial_tasks()
    assert {p["task_name"] for p in pairs} == {chain_task.name, other.name}
    assert all(p["task_hash"] and len(p["task_hash"]) == 64 for p in pairs)
    only = st.events(task=chain_task)
    assert set(only.column("trial_id").to_pylist()) == set(mine.column("trial_id").to_pylist())
    assert st.events(task=other).num_rows == theirs.num_rows
    assert st.events().num_rows == mine.num_rows + theirs.num_rows
    st.close()
    # compare uses only this task's trials unless told otherwise
    code, out, err = run(capsys, "compare", chain_path, "--store", db, "--json")
    assert code == 0, err
    n = sum(r["n"] for r in json.loads(out)["levels"])
    assert n == len(set(mine.column("trial_id").to_pylist()))
    code, out, err = run(capsys, "fit", chain_path, "--store", db, "-o", tmp_path / "f.yaml", "--json")
    assert code == 0, err
    code, out, err = run(capsys, "compare", chain_path, "--store", db, "--json", "--all-tasks")
    assert code == 0 and sum(r["n"] for r in json.loads(out)["levels"]) > n


def test_explicit_task_id_on_import(capsys, tmp_path, chain_task, chain_path):
    from vaplan.data import write_events

    f = tmp_path / "t.csv"
    write_events(synth(chain_task, trials=5, seed=3), str(f))
    db = tmp_path / "s.db"
    code, _, err = run(capsys, "trials", "import", f, "--store", db, "--task", chain_path, "--task-id", "rig-7")
    assert code == 0, err
    st = open_store(db)
    assert {p["task_id"] for p in st.trial_tasks()} == {"rig-7"}
    assert st.events(task={"task_id": "rig-7"}).num_rows == st.count()
    assert st.events(task={"task_id": "other"}).num_rows == 0
    st.close()


def test_an_old_store_migrates_in_place(tmp_path, chain_task):
    db = tmp_path / "old.db"
    st = open_store(db)
    st.add_table(synth(chain_task, trials=5, seed=1))
    st.close()
    with sqlite3.connect(db) as c:  # what a store of schema version 1 looked like
        c.execute("DROP TABLE trial_tasks")
        c.execute("DELETE FROM meta WHERE key = 'schema'")
    st = open_store(db)
    assert st.count() > 0 and st.trial_tasks() == []
    assert st.events(task=chain_task).num_rows == st.count()  # trials of unknown task are kept
    st.close()
    with sqlite3.connect(db) as c:
        assert c.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == (str(SCHEMA_VERSION),)
        assert c.execute("SELECT name FROM sqlite_master WHERE name = 'trial_tasks'").fetchone()


def test_unknown_names_in_trial_rows_suggest_the_nearest(capsys, tmp_path, chain_path):
    f = tmp_path / "typo.csv"
    f.write_text(_rows(["t1,ana,c,1,aa,A,manual,0,1,success,b,1", "t2,ana,c,1,a,AA,manual,0,1,success,b,1",
                        "t3,ana,c,1,a,A,manual,0,1,success,bb,1"]))
    code, out, err = run(capsys, "trials", "import", f, "--store", tmp_path / "s.db", "--task", chain_path, "--json")
    reasons = [r["reason"] for r in json.loads(out)["imports"][0]["rejects"]]
    assert code == 0 and len(reasons) == 3, err
    assert "did you mean 'a'?" in reasons[0] and "did you mean 'A'?" in reasons[1]
    assert "did you mean 'b'?" in reasons[2]


def test_degenerate_thesis_attribution_fit_is_flagged(capsys, tmp_path, examples_dir):
    """The shipped disinfection log: its trials go on after every fault until they finish, so the
    thesis attribution charges every module of every failed pass and E(start) collapses (flagged)."""
    db = tmp_path / "t.db"
    task = examples_dir / "disinfection.yaml"
    code, _, err = run(capsys, "trials", "import", examples_dir / "trials" / "disinfection_trials.csv", "--store", db,
                       "--task", task)
    assert code == 0, err
    code, _, err = run(capsys, "fit", task, "--store", db, "--attribution", "thesis", "-o", tmp_path / "t.yaml")
    assert code == 0 and "looks degenerate" in err and "--attribution local" in err
    code, _, err = run(capsys, "fit", task, "--store", db, "-o", tmp_path / "l.yaml")
    assert code == 0 and "looks degenerate" not in err


def test_thesis_attribution_collapses_e_on_trials_that_end_at_a_fault(tmp_path, examples_dir):
    """Trials whose faults end them (the thesis' setting: the disinfection task without its failure
    transitions): the thesis attribution blames every earlier module (the fixed start is not a
    module and keeps p = 1), and E(start) falls to a few per cent of the skeleton's."""
    from vaplan.model import task_to_dict

    doc = task_to_dict(vaplan.load_task(examples_dir / "disinfection.yaml"))
    for node in doc["nodes"].values():
        for mode in node.values():
            for g in mode.get("groups", [mode]) if isinstance(mode, dict) else ():
                g.pop("failure_to", None)
    task = vaplan.parse_task(doc)
    ev = synth(task, trials=280, operators=7, seed=2024, recovery=True)
    local = fit(task, ev, warn=False).task
    thesis = fit(task, ev, attribution="thesis", warn=False).task
    e0 = vaplan.optimum(task).expected_cost
    assert 0.5 * e0 < vaplan.optimum(local).expected_cost < 2 * e0
    assert vaplan.optimum(thesis).expected_cost < 0.1 * e0
    assert thesis.nodes["S"].modes["fixed"].groups[0].outcomes[0].p == 1


@pytest.mark.parametrize("kw, error", [
    ({"trials": -1}, "trials must be an integer >= 0, got -1"),
    ({"trials": 2.5}, "trials must be an integer >= 0, got 2.5"),
    ({"operators": 0}, "operators must be an integer >= 1, got 0"),
    ({"max_steps": 0}, "max_steps must be an integer >= 1, got 0"),
    ({"retry_rate": 1.0}, "retry_rate must be a number in [0, 1), got 1.0"),
    ({"retry_rate": -0.1}, "retry_rate must be a number in [0, 1), got -0.1"),
    ({"cv": float("nan")}, "cv must be a number >= 0, got nan"),
])
def test_synth_arguments_are_checked(chain_task, kw, error):
    with pytest.raises(InputError) as err:
        synth(chain_task, **{"trials": 3, **kw})
    assert str(err.value) == error
