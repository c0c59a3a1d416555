"""The trial store under hostile or careless input: passwords hidden in URL queries, malformed URLs,
damaged and foreign SQLite files, text fields kept as written, ``--strict`` all or nothing (and the
same answer on a rerun), formula-like cells in CSV exports. Real SQLite files, a real PostgreSQL
server (loopback), the CLI in-process or as a subprocess."""

from __future__ import annotations

import csv
import hashlib
import json
import subprocess
import sys

import pytest

from vaplan.cli import main
from vaplan.data import open_store
from vaplan.errors import InputError

HEADER = "trial_id,operator,condition,trial_index,node,subtask,mode,start,end,result,next_node,level"
GOOD_ROW = "t1,ana,c,1,a,A,manual,0,1,success,b,1"
SECRET = "s3cr3t-Pw"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _csv(tmp_path, rows, name="t.csv"):
    p = tmp_path / name
    p.write_text("\n".join([HEADER, *rows]) + "\n", encoding="utf-8")
    return p


def _md5(path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


# -- passwords ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("url", [
    f"postgresql://127.0.0.1:1/trials?password={SECRET}",
    f"postgresql://ana@127.0.0.1:1/trials?sslmode=disable&password={SECRET}",
    f"postgresql://ana@127.0.0.1:1/trials?passfile=/home/ana/{SECRET}.pgpass",
    f"postgresql://ana:{SECRET}@127.0.0.1:1/trials?sslpassword={SECRET}x",
])
def test_passwords_in_url_queries_are_never_shown(capsys, tmp_path, chain_path, url):
    with pytest.raises(InputError) as info:
        open_store(url)  # nothing listens on port 1
    assert SECRET not in str(info.value) and "***" in str(info.value)
    f = _csv(tmp_path, [GOOD_ROW])
    for argv in (["fit", chain_path, "--store", url, "-o", tmp_path / "f.yaml"],
                 ["trials", "import", f, "--store", url], ["compare", chain_path, "--store", url]):
        code, out, err = run(capsys, *argv)
        assert code == 2 and SECRET not in out + err and len(err.strip().splitlines()) == 1, err


def test_redaction_of_every_password_bearing_part():
    from vaplan.data.store import redact_url

    assert redact_url(f"postgresql://h/db?user=ana&password={SECRET}&sslmode=require") == \
        "postgresql://h/db?user=ana&password=***&sslmode=require"
    assert redact_url("postgresql://h/db?passfile=/x/p&PASSWORD=a%20b") == "postgresql://h/db?passfile=***&PASSWORD=***"
    assert redact_url("postgresql://h/db?password=a%20b", "auth a b failed at a%20b") == "auth *** failed at ***"
    assert redact_url("postgresql://u:p@[::1/db") == "postgresql://u:***@[::1/db"  # malformed, still redacted
    assert redact_url("trials.db") == "trials.db"


def test_a_password_in_the_query_shows_nowhere_and_keeps_the_journal(capsys, tmp_path, chain_path,
                                                                     postgres_url, fresh_postgres, monkeypatch):
    from vaplan.runtime.journal import journal_path

    url = fresh_postgres("hostile_pw") + f"?password={SECRET}"
    monkeypatch.setenv("VAPLAN_JOURNAL_DIR", str(tmp_path / "journal"))
    code, out, err = run(capsys, "simulate", chain_path, "--optimal", "--trials", "3", "--store", url)
    assert code == 0, err
    assert "written to" in err and SECRET not in out + err and "password=***" in err
    code, out, err = run(capsys, "fit", chain_path, "--store", url, "-o", tmp_path / "fit.yaml")
    assert code == 0, err
    text = (tmp_path / "fit.yaml").read_text()
    assert "password=***" in text and SECRET not in text + out + err
    # the journal's name does not show the password, nor change with it
    assert journal_path(url) == journal_path(url.replace(SECRET, "another")) and SECRET not in journal_path(url)
    assert SECRET not in " ".join(p.name for p in (tmp_path / "journal").iterdir())


# -- malformed URLs -------------------------------------------------------------------------------------
@pytest.mark.parametrize("url, why", [
    (f"postgresql://u:{SECRET}@127.0.0.1:notaport/db", "port 'notaport' is not a number"),
    (f"postgresql://u:{SECRET}@127.0.0.1:99999/db", "port '99999' is not a number in 1-65535"),
    (f"postgresql://u:{SECRET}@[::1/db", "ipv6"),
    (f"mysql://u:{SECRET}@h/db", "no driver"),
    (f"postgresql+psycopg2://u:{SECRET}@127.0.0.1/db", "no driver (psycopg2)"),
    ("nosuchdb+nodriver://h/db", "no driver"),
    ("://h/db", "no scheme"),
])
def test_malformed_store_urls_are_one_line(capsys, tmp_path, url, why):
    f = _csv(tmp_path, [GOOD_ROW])
    code, out, err = run(capsys, "trials", "import", f, "--store", url)
    assert code == 2 and len(err.strip().splitlines()) == 1 and why in err and SECRET not in err, err
    p = subprocess.run([sys.executable, "-m", "vaplan", "trials", "export", "--store", url, "-o",
                        str(tmp_path / "x.csv")], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and why in p.stderr, p.stderr


# -- damaged and foreign SQLite files ----------------------------------------------------------------------
def _store_with_rows(tmp_path, n=3000):
    f = _csv(tmp_path, [f"t{i},ana,c,1,a,A,manual,0,1,success,b,1" for i in range(n)], "many.csv")
    db = tmp_path / "s.db"
    with open_store(db) as st:
        from vaplan.data import import_file

        import_file(st, str(f))
    return db


@pytest.mark.parametrize("damage", ["zeroed page", "random bytes"])
def test_a_damaged_sqlite_store_is_one_line_and_left_as_it_is(capsys, tmp_path, chain_path, damage):
    db = _store_with_rows(tmp_path)
    if damage == "zeroed page":
        with open(db, "r+b") as fh:
            fh.seek(4096 * 3)
            fh.write(b"\0" * 4096)
    else:
        db.write_bytes(bytes(range(256)) * 16)
    before = _md5(db)
    f = _csv(tmp_path, ["x1,ana,c,1,a,A,manual,0,1,success,b,1"], "new.csv")
    for argv in (["trials", "export", "--store", db, "-o", tmp_path / "x.csv"],
                 ["trials", "import", f, "--store", db],
                 ["fit", chain_path, "--store", db, "-o", tmp_path / "f.yaml"],
                 ["compare", chain_path, "--store", db]):
        code, out, err = run(capsys, *argv)
        assert code == 2 and len(err.strip().splitlines()) == 1 and str(db.name) in err, (argv, err)
        assert "damaged" in err, err
    assert _md5(db) == before
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "f.yaml").exists()


def test_a_foreign_sqlite_file_is_refused_untouched(capsys, tmp_path):
    import sqlite3

    db = tmp_path / "foreign.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE events (kind TEXT, at REAL)")
    con.execute("INSERT INTO events VALUES ('boot', 1.5)")
    con.commit()
    con.close()
    before = _md5(db)
    f = _csv(tmp_path, [GOOD_ROW])
    code, out, err = run(capsys, "trials", "import", f, "--store", db)
    assert code == 2 and "not a vaplan trial store" in err and len(err.strip().splitlines()) == 1, err
    assert _md5(db) == before and sorted(p.name for p in tmp_path.iterdir()) == ["foreign.db", "t.csv"]
    con = sqlite3.connect(db)
    assert [r[0] for r in con.execute("SELECT name FROM sqlite_master")] == ["events"]
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    con.close()


# -- text kept as written --------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_text_fields_are_kept_exactly(capsys, tmp_path, fmt):
    values = [" lead", "lead ", "\x1f", "a\u2028b", "\u00a0x", "tab\there"]
    rows = [{"trial_id": f"t{i}", "operator": v, "condition": v, "trial_index": 1, "node": " a ", "subtask": "A",
             "mode": " manual", "start": 0, "end": 1, "result": "success ", "next_node": "b"}
            for i, v in enumerate(values)]
    f = tmp_path / f"t.{fmt}"
    if fmt == "csv":
        with open(f, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    else:
        f.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    code, out, err = run(capsys, "trials", "import", f, "--store", tmp_path / "s.db")
    assert code == 0 and "6 added" in out, (out, err)
    with open_store(tmp_path / "s.db") as st:
        ev = st.events().to_pylist()
    assert [e["operator"] for e in ev] == values and [e["condition"] for e in ev] == values
    # names and categories lose the ASCII blanks around them (documented), nothing else
    assert {e["node"] for e in ev} == {"a"} and {e["mode"] for e in ev} == {"manual"}
    assert {e["result"] for e in ev} == {"success"}


# -- --strict: all or nothing, the same answer every time -----------------------------------------------------
def test_strict_is_all_or_nothing_and_a_rerun_says_the_same(capsys, tmp_path):
    db = tmp_path / "s.db"
    ok = _csv(tmp_path, [GOOD_ROW], "ok.csv")
    bad = _csv(tmp_path, ["t2,ana,c,1,a,A,manaul,0,1,success,b,1", "t3,ana,c,1,a,A,manual,0,1,success,b,1"], "bad.csv")
    for _ in range(2):
        code, out, err = run(capsys, "trials", "import", ok, bad, "--store", db, "--strict")
        assert code == 2 and "1 row(s) rejected: nothing was imported" in err, err
        assert "row 1: unknown mode 'manaul'" in out and "did you mean 'manual'?" in out, out
        with open_store(db) as st:
            assert st.count() == 0 and st.imports() == [] and st.rejects() == []
    code, out, err = run(capsys, "trials", "import", ok, "--store", db, "--strict")
    assert code == 0 and "1 added" in out
    # a file imported before (without --strict) with a reject: --strict still says so
    assert run(capsys, "trials", "import", bad, "--store", db)[0] == 0
    for _ in range(2):
        code, out, err = run(capsys, "trials", "import", bad, "--store", db, "--strict")
        assert code == 2 and "1 row(s) were rejected when the file was first imported" in err, err
    with open_store(db) as st:
        assert st.count() == 2


def test_strict_in_the_api(tmp_path):
    from vaplan.data import import_file

    bad = _csv(tmp_path, ["t2,ana,c,1,a,A,manaul,0,1,success,b,1", GOOD_ROW])
    with open_store(tmp_path / "s.db") as st:
        s = import_file(st, str(bad), strict=True)
        assert (s.added, s.rejected, s.skipped) == (0, 1, False) and st.count() == 0 and not st.imports()
        s = import_file(st, str(bad))
        assert (s.added, s.rejected) == (1, 1)
        s = import_file(st, str(bad), strict=True)
        assert s.skipped and s.rejected == 1


# -- CSV exports are safe in a spreadsheet ---------------------------------------------------------------------
def test_formula_like_cells_are_quoted_on_export_and_round_trip(capsys, tmp_path):
    evil = ["=cmd|' /C calc'!A0", "+1+1", "-2+3", "@SUM(A1)", "\tx", "\rx", "'=already", "''+two", "plain", "'quoted"]
    rows = [[v if i % 2 else f"t{i}", v, "c", "1", "a", "A", "manual", "0", "1", "success", "b", "1"]
            for i, v in enumerate(evil)]
    f = tmp_path / "evil.csv"
    with open(f, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(HEADER.split(","))
        w.writerows(rows)
    db = tmp_path / "s.db"
    assert run(capsys, "trials", "import", f, "--store", db)[0] == 0
    with open_store(db) as st:
        stored = st.events().to_pylist()
    p = subprocess.run([sys.executable, "-m", "vaplan", "trials", "export", "--store", str(db), "-o",
                        str(tmp_path / "out.csv")], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "out.csv", newline="", encoding="utf-8") as fh:
        cells = [c for row in csv.reader(fh) for c in row]
    assert not [c for c in cells if c[:1] in ("=", "+", "@", "\t", "\r")]  # no cell starts like a formula
    assert not [c for c in cells if c.startswith("-") and not c.lstrip("-").replace(".", "").isdigit()]
    by_op = {e["operator"]: e for e in stored}
    assert by_op["=cmd|' /C calc'!A0"]["operator"] == "=cmd|' /C calc'!A0"
    assert {"'=cmd|' /C calc'!A0", "'-2+3", "'@SUM(A1)", "''+two", "'=already", "plain", "'quoted"} <= set(cells)
    # the export imports back to exactly the same events
    db2 = tmp_path / "again.db"
    assert run(capsys, "trials", "import", tmp_path / "out.csv", "--store", db2)[0] == 0
    with open_store(db2) as st:
        again = st.events().to_pylist()
    key = ("trial_id", "operator", "condition", "node", "mode", "start", "end", "result")
    assert [tuple(e[k] for k in key) for e in again] == [tuple(e[k] for k in key) for e in stored]
