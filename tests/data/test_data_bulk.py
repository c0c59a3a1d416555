"""Bulk paths of the store: the row hash against a plain reference, column-wise reads of awkward
text, the hash-scheme guard, progress bars on a terminal only."""

from __future__ import annotations

import os
import pty
import select
import sqlite3
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan.data import open_store
from vaplan.data._hash import canonical_rows, murmur3_128, row_hashes
from vaplan.data.schema import COLUMNS, arrow_schema
from vaplan.errors import InputError

M = (1 << 64) - 1


def _rotl(x, r):
    return ((x << r) | (x >> (64 - r))) & M


def _fmix(k):
    k ^= k >> 33
    k = (k * 0xFF51AFD7ED558CCD) & M
    k ^= k >> 33
    k = (k * 0xC4CEB9FE1A85EC53) & M
    return k ^ (k >> 33)


def murmur_reference(data: bytes) -> bytes:
    """MurmurHash3_x64_128, seed 0, written out plainly from the reference C code."""
    c1, c2 = 0x87C37B91114253D5, 0x4CF5AD432745937F
    h1 = h2 = 0
    nb = len(data) // 16
    for i in range(nb):
        k1 = int.from_bytes(data[16 * i : 16 * i + 8], "little")
        k2 = int.from_bytes(data[16 * i + 8 : 16 * i + 16], "little")
        h1 ^= (_rotl((k1 * c1) & M, 31) * c2) & M
        h1 = (_rotl(h1, 27) + h2) & M
        h1 = (h1 * 5 + 0x52DCE729) & M
        h2 ^= (_rotl((k2 * c2) & M, 33) * c1) & M
        h2 = (_rotl(h2, 31) + h1) & M
        h2 = (h2 * 5 + 0x38495AB5) & M
    tail = data[16 * nb :]
    if len(tail) > 8:
        h2 ^= (_rotl((int.from_bytes(tail[8:], "little") * c2) & M, 33) * c1) & M
    if tail:
        h1 ^= (_rotl((int.from_bytes(tail[:8], "little") * c1) & M, 31) * c2) & M
    h1 ^= len(data)
    h2 ^= len(data)
    h1 = (h1 + h2) & M
    h2 = (h2 + h1) & M
    h1, h2 = _fmix(h1), _fmix(h2)
    h1 = (h1 + h2) & M
    h2 = (h2 + h1) & M
    return h1.to_bytes(8, "little") + h2.to_bytes(8, "little")


def test_murmur_known_vector():
    d = b"The quick brown fox jumps over the lazy dog"
    got = murmur3_128(d, np.array([0, len(d)]))
    assert bytes(got[0]).hex() == "6c1b07bc7bbc4be347939ac4a93c437a" == murmur_reference(d).hex()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.binary(max_size=70), max_size=30))
def test_murmur_matches_reference(chunks):
    data = b"".join(chunks)
    off = np.cumsum([0, *map(len, chunks)])
    got = murmur3_128(data, off)
    assert [bytes(r) for r in got] == [murmur_reference(c) for c in chunks]


text = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=8) | st.sampled_from(
    ["", "\x00", "a\x00b", "\x1f", "x\x1fy\x1f", "\xff", "\n", "é"]
)
row = st.fixed_dictionaries({
    "trial_id": text, "operator": text, "condition": text, "trial_index": st.integers(0, 2**40),
    "node": text, "subtask": text, "mode": st.sampled_from(["autonomous", "manual", "fixed", "recovery"]),
    "start": st.floats(-1e12, 1e12, allow_nan=False), "end": st.floats(-1e12, 1e12, allow_nan=False),
    "result": st.sampled_from(["success", "retry", "fault"]), "next_node": text,
    "level": st.none() | st.integers(0, 9), "plan": text, "features": st.none() | text,
})


def _table(rows):
    return pa.Table.from_pylist(rows, schema=arrow_schema())


@settings(max_examples=40, deadline=None)
@given(st.lists(row, min_size=1, max_size=12))
def test_row_hash_is_content_identity(rows):
    """Equal rows hash equal, different rows differently (checked on the canonical encoding too)."""
    h = [bytes(x) for x in row_hashes(_table(rows), COLUMNS)]
    enc = canonical_rows(_table(rows), COLUMNS).to_pylist()
    for i in range(len(rows)):
        for j in range(len(rows)):
            same = rows[i] == rows[j] and repr(rows[i]["start"]) == repr(rows[j]["start"]) and repr(rows[i]["end"]) == repr(rows[j]["end"])
            assert (enc[i] == enc[j]) == same
            assert (h[i] == h[j]) == same
    # a row hashes the same alone as in a table (no dependence on position or neighbours)
    assert bytes(row_hashes(_table(rows[-1:]), COLUMNS)[0]) == h[-1]


AWKWARD = ["", "plain", "comma,here", 'quote"s', "new\nline", "tab\tx", "unit\x1fsep", "ünïcødé ✓", "a" * 300, "\\x00"]


def _awkward_rows(n=40):
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        w = [AWKWARD[int(k)] for k in rng.integers(0, len(AWKWARD), 6)]
        out.append({
            "trial_id": f"t{i}{w[0]}", "operator": w[1], "condition": w[2], "trial_index": i, "node": "n" + w[3],
            "subtask": w[4], "mode": "manual", "start": float(rng.normal()) * 1e3, "end": float(rng.normal()) * 1e3 + 5e3,
            "result": "success", "next_node": "x", "level": None if i % 3 else i, "plan": w[5],
            "features": None if i % 2 else '{"k": "' + w[0].replace('"', "'").replace("\\", "/").replace("\n", " ") + '"}',
        })
    return out


def _check_read_back(st):
    rows = _awkward_rows()
    tb = _table(rows)
    s = st.add_table(tb)
    assert s.added == len(rows)
    assert st.events().equals(tb)
    sub = st.events(where={"operator": [AWKWARD[3], AWKWARD[6]]}, columns=("start", "trial_id", "features"))
    want = tb.filter(pa.compute.is_in(tb.column("operator"), pa.array([AWKWARD[3], AWKWARD[6]])))
    assert sub.column_names == ["start", "trial_id", "features"]
    assert sub.equals(want.select(["start", "trial_id", "features"]))
    assert st.add_table(tb).added == 0  # dedup through the unique index / ON CONFLICT


def test_sqlite_reads_awkward_text_exactly(tmp_path):
    with open_store(tmp_path / "s.db") as st:
        _check_read_back(st)
        assert st.events(where={"operator": "nobody"}).num_rows == 0


@pytest.mark.postgres
def test_postgres_reads_awkward_text_exactly(fresh_postgres):
    with open_store(fresh_postgres("vaplan_bulk")) as st:
        _check_read_back(st)


@pytest.mark.postgres
def test_postgres_kill_mid_import_leaves_store_unchanged(fresh_postgres, chain_task, kill_mid_import):
    kill_mid_import(fresh_postgres("vaplan_kill"), chain_task)


def test_store_with_another_hash_scheme_is_refused(tmp_path):
    db = tmp_path / "old.db"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE events (id INTEGER PRIMARY KEY, row_hash VARCHAR(32) NOT NULL UNIQUE)")
    con.commit()
    con.close()
    with pytest.raises(InputError, match="row hashes"):
        open_store(db)
    with open_store(tmp_path / "new.db"):
        pass
    with open_store(tmp_path / "new.db") as st:  # reopening a current store is fine
        assert st.count() == 0


def _run_in_pty(argv, cwd):
    """Run the CLI with stdout/stderr on a pseudo-terminal; return everything it drew."""
    mfd, sfd = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from vaplan.cli import main; sys.exit(main(sys.argv[1:]))", *argv],
                            stdin=subprocess.DEVNULL, stdout=sfd, stderr=sfd, cwd=cwd,
                            env={**os.environ, "COLUMNS": "100", "TERM": "xterm"})
    os.close(sfd)
    out = b""
    while True:
        r, _, _ = select.select([mfd], [], [], 60)
        if not r:
            break
        try:
            chunk = os.read(mfd, 1 << 16)
        except OSError:
            break
        if not chunk:
            break
        out += chunk
    os.close(mfd)
    assert proc.wait(timeout=60) == 0, out.decode(errors="replace")[-2000:]
    return out.decode(errors="replace")


def test_progress_bars_on_a_terminal_only(tmp_path, chain_path):
    n = 60_000
    big = pa.table({
        "trial_id": [f"p{i}" for i in range(n)], "operator": [""] * n, "condition": [""] * n,
        "trial_index": pa.array([1] * n), "node": ["S"] * n, "subtask": [""] * n, "mode": ["fixed"] * n,
        "start": pa.array([0.0] * n), "end": pa.array([1.0] * n), "result": ["success"] * n, "next_node": ["a"] * n,
    })
    import pyarrow.csv as pcsv

    pcsv.write_csv(big, str(tmp_path / "big.csv"))
    db = str(tmp_path / "s.db")
    shown = _run_in_pty(["trials", "import", "big.csv", "--store", db], tmp_path)
    assert "inserting big.csv" in shown and "60000 rows read, 60000 added" in shown
    shown = _run_in_pty(["fit", chain_path, "--store", db, "-o", "fit.yaml"], tmp_path)
    assert "fitting" in shown and "loading events" in shown
    # not a terminal: no bar, only the summary
    p = subprocess.run([sys.executable, "-m", "vaplan", "fit", chain_path, "--store", db, "-o", "f2.yaml"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert p.returncode == 0 and "loading events" not in p.stderr and "fitted task (from 60000 events) written to f2.yaml" in p.stderr


@settings(max_examples=25, deadline=None)
@given(st.lists(row, min_size=0, max_size=15))
def test_sqlite_store_round_trips_any_rows(rows):
    """Whatever text (control characters, char(31), NUL, non-ASCII) and floats go in come back
    exactly, in insertion order, duplicates stored once."""
    with open_store("sqlite://") as store:
        tb = _table(rows)
        s = store.add_table(tb)
        seen, keep = set(), []
        for i, r in enumerate(rows):
            k = (tuple(r.items()), repr(r["start"]), repr(r["end"]))
            if k not in seen:
                seen.add(k)
                keep.append(i)
        assert s.added == len(keep) and s.duplicates == len(rows) - len(keep)
        assert store.events().equals(tb.take(pa.array(keep, pa.int64())))
