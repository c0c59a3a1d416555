"""A store holding trials of several tasks: every writer records the task, and ``fit`` and
``compare`` use only the given task's trials -- by its identity (the graph), not its name -- and
say how many trials of other tasks they skipped."""

from __future__ import annotations

import json
import sqlite3

import vaplan
from vaplan.cli import main
from vaplan.data import open_store, synth
from vaplan.data.store import SCHEMA_VERSION, task_structure_hash
from vaplan.model import task_to_dict
from vaplan.testing import TOY_TASKS

A = TOY_TASKS["pick"]  # the README tutorial

# the same name, another graph: a regrasp outcome back to find
B = A.replace("{to: G, p: 0.6}", "{to: G, p: 0.6}, {to: find, p: 0.3}")


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def files(tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text(A)
    b.write_text(B)
    return a, b


def test_the_identity_is_the_graph_not_the_numbers_or_the_name():
    a, b = vaplan.loads_task(A), vaplan.loads_task(B)
    assert a.name == b.name and task_structure_hash(a) != task_structure_hash(b)
    doc = task_to_dict(a)
    doc["name"] = "renamed"
    doc["nodes"]["take"]["autonomous"]["next"][0]["p"] = 0.2
    doc["nodes"]["take"]["autonomous"]["failure_to"] = "take"  # a fit may learn another destination
    assert task_structure_hash(vaplan.parse_task(doc)) == task_structure_hash(a)


def test_synth_into_a_store_records_the_task(capsys, tmp_path):
    a, _ = files(tmp_path)
    db = tmp_path / "s.db"
    code, _, err = run(capsys, "trials", "synth", a, "--trials", "6", "--store", db)
    assert code == 0, err
    with open_store(db) as st:
        tags = st.trial_tasks()
        assert len(tags) == 6 and {t["task_structure"] for t in tags} == {task_structure_hash(vaplan.load_task(a))}


def test_fit_and_compare_skip_the_trials_of_a_task_of_the_same_name(capsys, tmp_path):
    a, b = files(tmp_path)
    db = tmp_path / "s.db"
    assert run(capsys, "trials", "synth", a, "--trials", "40", "--levels", "all", "--store", db)[0] == 0
    assert run(capsys, "trials", "synth", b, "--trials", "30", "--levels", "all", "--seed", "7", "--store", db)[0] == 0
    code, out, err = run(capsys, "fit", a, "--store", db, "-o", tmp_path / "fa.yaml", "--json")
    assert code == 0, err
    assert json.loads(out)["trials"] == {"of_task": 40, "unknown": 0, "skipped_other_tasks": 30}
    assert "fit: used 40 trials of this task; skipped 30 trials of other tasks (--all-tasks uses them)" in err
    fitted = vaplan.load_task(tmp_path / "fa.yaml")
    with open_store(db) as st:
        only_a = st.events(task=vaplan.load_task(a))
    # fitted from A's trials alone: its regrasp-free grasp never goes back to find
    assert set(only_a.column("trial_id").to_pylist()) == {f"s0-{k}" for k in range(1, 41)}
    assert [o.to for o in fitted.nodes["take"].modes["autonomous"].groups[0].outcomes] == ["G"]
    # the fitted file is the same task as its skeleton: compare finds the skeleton's trials
    code, out, err = run(capsys, "compare", tmp_path / "fa.yaml", "--store", db, "--json")
    assert code == 0 and sum(r["n"] for r in json.loads(out)["levels"]) == 40
    assert "compare: used 40 trials of this task; skipped 30 trials of other tasks" in err
    code, out, err = run(capsys, "compare", b, "--store", db, "--json")
    assert sum(r["n"] for r in json.loads(out)["levels"]) == 30 and "skipped 40 trials" in err
    code, out, err = run(capsys, "compare", a, "--store", db, "--json", "--all-tasks")
    assert sum(r["n"] for r in json.loads(out)["levels"]) == 70 and "skipped" not in err


def test_a_store_of_schema_2_migrates_and_matches_its_old_rows_by_name(tmp_path):
    a = vaplan.loads_task(A)
    db = tmp_path / "v2.db"
    with open_store(db) as st:
        st.add_table(synth(a, trials=5, seed=1), task=a)
    with sqlite3.connect(db) as c:  # what a store of schema version 2 looked like
        c.execute("ALTER TABLE trial_tasks DROP COLUMN task_structure")
        c.execute("UPDATE meta SET value = '2' WHERE key = 'schema'")
    with open_store(db) as st:
        assert {t["task_structure"] for t in st.trial_tasks()} == {None}
        rows, sel = st.events_of_task(a)
        assert rows.num_rows == st.count() and (sel.of_task, sel.unknown, sel.other) == (5, 0, 0)
        assert st.events_of_task(vaplan.loads_task(A.replace("name: Pick", "name: Place")))[1].other == 5
    with sqlite3.connect(db) as c:
        assert c.execute("SELECT value FROM meta WHERE key = 'schema'").fetchone() == (str(SCHEMA_VERSION),)


def test_import_without_a_task_says_the_trials_are_of_unknown_task(capsys, tmp_path):
    from vaplan.data import write_events

    a, _ = files(tmp_path)
    log = tmp_path / "t.csv"
    write_events(synth(vaplan.load_task(a), trials=3), str(log))
    code, _, err = run(capsys, "trials", "import", log, "--store", tmp_path / "s.db")
    assert code == 0 and "recorded as of unknown task" in err
    code, _, err = run(capsys, "trials", "import", log, "--store", tmp_path / "t.db", "--task", a)
    assert code == 0 and "unknown task" not in err
