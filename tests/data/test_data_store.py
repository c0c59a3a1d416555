"""The trial store: API, rejection cases, idempotency, formats, kill-mid-import, PostgreSQL."""

from __future__ import annotations

import json

import pyarrow as pa
import pytest

from vaplan.cli import main
from vaplan.data import Event, import_file, open_store, synth, write_events, write_rosbag
from vaplan.data.schema import COLUMNS

HEADER = ",".join(COLUMNS[:11])
GOOD = "t1,ana,c,1,S,,fixed,0,1,success,a"


def _csv(tmp_path, lines, name="log.csv", header=HEADER):
    p = tmp_path / name
    p.write_text("\n".join([header, *lines]) + "\n")
    return str(p)


@pytest.mark.parametrize(
    "row, reason",
    [
        ("t1,ana,c,1,,,fixed,0,1,success,a", "missing field 'node'"),
        ("t1,ana,c,1,S,,fixed,0,1,success,", "missing field 'next_node'"),
        ("t1,ana,c,1,S,,fixed,5,1,success,a", "end < start"),
        ("t1,ana,c,1,zz,,fixed,0,1,success,a", "unknown node 'zz'"),
        ("t1,ana,c,1,a,Q,manual,0,1,success,b", "unknown subtask 'Q'"),
        ("t1,ana,c,1,a,B,manual,0,1,success,b", "does not match node 'a'"),
        ("t1,ana,c,1,a,A,teleop,0,1,success,b", "unknown mode 'teleop'"),
        ("t1,ana,c,1,S,,manual,0,1,success,a", "has no manual mode"),
        ("t1,ana,c,1,a,A,manual,0,1,done,b", "unknown result 'done'"),
        ("t1,ana,c,1,a,A,manual,0,1,success,c", "not a successor of 'a'"),
        ("t1,ana,c,1,a,A,manual,0,1,success,nowhere", "unknown next_node"),
        ("t1,ana,c,x,a,A,manual,0,1,success,b", "trial_index: must be a non-negative integer"),
        ("t1,ana,c,1,a,A,manual,zero,1,success,b", "start: not a number of seconds or an ISO-8601"),
        ("t1,ana,c,1,a,A,manual,0,1,success", "wrong number of fields"),
    ],
)
def test_each_rejection_case(tmp_path, chain_task, row, reason):
    path = _csv(tmp_path, [GOOD, row])
    with open_store(tmp_path / "s.db") as st:
        s = import_file(st, path, task=chain_task)
        assert (s.rows, s.added, s.rejected) == (2, 1, 1)
        (rej,) = st.rejects()
        assert rej.row == 2 and rej.file == path and reason in rej.reason, rej.reason
        assert st.count() == 1


def test_bad_features_json_and_wrong_types(tmp_path, chain_task):
    hdr = HEADER + ",level,plan,features"
    path = _csv(tmp_path, [GOOD + ',,,"{""d"": 1}"', GOOD.replace("t1", "t2") + ",,,{bad", GOOD.replace("t1", "t3") + ",,,[1]"], header=hdr)
    with open_store(tmp_path / "s.db") as st:
        s = import_file(st, path, task=chain_task)
        assert s.added == 1 and s.rejected == 2
        reasons = [r.reason for r in st.rejects()]
        assert "bad JSON" in reasons[0] and "must be a JSON object" in reasons[1]
        assert json.loads(st.events().column("features")[0].as_py()) == {"d": 1}
    jl = tmp_path / "x.jsonl"
    good = dict(trial_id="j", operator="", condition="", trial_index=1, node="S", subtask="", mode="fixed",
                start=0, end=1, result="success", next_node="a")
    jl.write_text("\n".join([json.dumps(good), json.dumps({**good, "start": True}), "{not json", json.dumps({**good, "trial_index": 1.5})]) + "\n")
    with open_store(tmp_path / "j.db") as st:
        s = import_file(st, str(jl), task=chain_task)
        assert (s.added, s.rejected) == (1, 3)
        rows = {r.row: r.reason for r in st.rejects()}
        assert "wrong type" in rows[2] and "bad JSON" in rows[3] and "integer" in rows[4]


def test_missing_column_is_one_line_error(tmp_path, capsys):
    path = _csv(tmp_path, ["t1,c,1"], header="trial_id,condition,trial_index")
    code = main(["trials", "import", path, "--store", str(tmp_path / "s.db")])
    err = capsys.readouterr().err
    assert code == 2 and "missing column(s): operator" in err and len(err.strip().splitlines()) == 1


def test_idempotent_same_file_and_overlap(tmp_path, chain_task):
    tb = synth(chain_task, trials=50, seed=1)
    write_events(tb, str(tmp_path / "a.csv"))
    write_events(tb, str(tmp_path / "a.parquet"))
    with open_store(tmp_path / "s.db") as st:
        s1 = import_file(st, str(tmp_path / "a.csv"), task=chain_task)
        assert s1.added == tb.num_rows
        s2 = import_file(st, str(tmp_path / "a.csv"), task=chain_task)
        assert s2.skipped and s2.added == 0
        s3 = import_file(st, str(tmp_path / "a.parquet"), task=chain_task)  # same rows, other file
        assert s3.added == 0 and s3.duplicates == tb.num_rows
        assert st.count() == tb.num_rows and len(st.imports()) == 2
        assert st.events().equals(tb)


def test_formats_round_trip(tmp_path, chain_task):
    tb = synth(chain_task, trials=30, seed=2, levels="all", recovery=True)
    write_events(tb, str(tmp_path / "e.jsonl"))
    write_rosbag(tb, str(tmp_path / "bag_sqlite"))
    write_rosbag(tb, str(tmp_path / "bag_mcap"), storage="mcap", topic="/other")
    for name, kw in [("e.jsonl", {}), ("bag_sqlite", {}), ("bag_mcap", {"topic": "/other"})]:
        with open_store(tmp_path / f"{name}.db") as st:
            s = import_file(st, str(tmp_path / name), task=chain_task, **kw)
            assert s.rejected == 0 and s.added == tb.num_rows, name
            assert st.events().equals(tb), name
    with open_store(tmp_path / "x.db") as st, pytest.raises(Exception, match="no topic /vaplan/events"):
        import_file(st, str(tmp_path / "bag_mcap"))


def test_iso_times_and_where(tmp_path, chain_task):
    lines = ["t1,ana,c,1,S,,fixed,2024-01-01T00:00:00Z,2024-01-01T00:00:02.5+00:00,success,a",
             "t2,bo,d,2,S,,fixed,0,1,success,a"]
    with open_store(tmp_path / "s.db") as st:
        import_file(st, _csv(tmp_path, lines), task=chain_task)
        ev = st.events(where={"operator": "ana"})
        assert ev.num_rows == 1 and ev.column("end")[0].as_py() - ev.column("start")[0].as_py() == 2.5
        assert st.count({"trial_index": 2}) == 1 and st.count({"operator": ["ana", "bo"]}) == 2


def test_python_api_trial_recorder(tmp_path, chain_task):
    with open_store(tmp_path / "s.db") as st:
        with st.trial("r1", operator="ana", level=1, plan=["A"], task=chain_task) as t:
            t.record(node="S", mode="fixed", start=0, end=1, result="success", next_node="a")
            t.record(node="a", subtask="A", mode="autonomous", start=1, end=6, result="fault", features={"x": 1})
        assert t.summary.added == 2
        s = st.add_events([Event(trial_id="r2", node="a", subtask="A", mode="manual", start=3, end=1, result="fault")],
                          task=chain_task)
        assert s.rejected == 1 and s.added == 0 and "end < start" in s.rejects[0].reason
        ev = st.events()
        assert ev.column("plan").to_pylist() == ["A", "A"] and ev.column("level").to_pylist() == [1, 1]


def test_kill_mid_import_leaves_store_unchanged(tmp_path, chain_task, kill_mid_import):
    kill_mid_import(str(tmp_path / "s.db"), chain_task)


def test_on_chunk_sees_each_chunk_before_the_commit(tmp_path, chain_task, monkeypatch):
    from vaplan.data import store as store_module

    monkeypatch.setattr(store_module, "CHUNK", 2)
    path = _csv(tmp_path, [f"t{i},ana,c,1,S,,fixed,0,1,success,a" for i in range(5)])
    seen = []

    class Interrupted(Exception):
        pass

    def stop_at_the_second(loaded, total):
        seen.append((loaded, total))
        if len(seen) == 2:
            raise Interrupted

    with open_store(tmp_path / "s.db") as st:
        with pytest.raises(Interrupted):
            import_file(st, path, task=chain_task, on_chunk=stop_at_the_second)
        assert seen == [(2, 5), (4, 5)] and st.count() == 0 and len(st.imports()) == 0  # rolled back
        seen.clear()
        s = import_file(st, path, task=chain_task, on_chunk=lambda loaded, total: seen.append((loaded, total)))
        assert s.added == 5 and seen == [(2, 5), (4, 5), (5, 5)] and st.count() == 5


def test_cli_import_export_summary(tmp_path, chain_path, capsys):
    db = str(tmp_path / "s.db")
    path = _csv(tmp_path, [GOOD, "t1,ana,c,1,S,,fixed,5,1,success,a"])
    assert main(["trials", "import", path, "--store", db, "--task", chain_path, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["imports"][0]
    assert (out["rows"], out["added"], out["rejected"]) == (2, 1, 1) and out["rejects"][0]["row"] == 2
    assert main(["trials", "import", path, "--store", db, "--strict"]) == 2  # skipped, but it had a reject
    assert main(["trials", "export", "--store", db, "-o", str(tmp_path / "o.parquet")]) == 0
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "o.parquet").num_rows == 1


@pytest.mark.postgres
def test_postgres_round_trip(postgres_url, tmp_path, chain_task):
    tb = synth(chain_task, trials=200, seed=5, recovery=True, levels="all")
    write_events(tb, str(tmp_path / "a.csv"))
    with open_store(postgres_url) as st:
        s = import_file(st, str(tmp_path / "a.csv"), task=chain_task)
        assert s.added == tb.num_rows
        assert import_file(st, str(tmp_path / "a.csv")).skipped
        assert st.add_events(tb.slice(0, 5).to_pylist()).added == 0  # row-level dedup
        assert st.events().equals(tb)
        assert st.count({"level": 1}) == tb.filter(pa.compute.equal(tb.column("level"), 1)).num_rows
    assert main(["compare", str(tmp_path / "x.yaml"), "--store", postgres_url]) == 2  # missing task: error line
