"""Trial-data benchmarks: import 1,000,000 events from CSV and Parquet (<= 30 s), fit on 1,000,000
stored events end to end (load + fit, <= 10 s), on SQLite and on a throwaway PostgreSQL server.

Baselines, measured in the same run: reading the file with pyarrow alone (import), and for the
store paths the plain-cursor floor (``sqlite3`` ``executemany`` of the same rows into a bare table
with no index, no validation, no hashing; ``fetchall`` of the stored rows). Medians over repeats.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import statistics
import tempfile
import time

N_EVENTS = 1_000_000
REPEATS = 3


def _events(n: int):
    import pyarrow as pa
    import pyarrow.compute as pc

    import vaplan
    from vaplan.data import synth

    task = vaplan.load_task(os.path.join(os.path.dirname(vaplan.__file__), "examples", "disinfection.yaml"))
    base = synth(task, trials=20_000, operators=10, seed=1, recovery=True, retry_rate=0.05)
    parts, total, rep = [], 0, 0
    while total < n:
        ids = pc.binary_join_element_wise(base.column("trial_id"), pa.scalar(f"-r{rep}"), "")
        parts.append(base.set_column(0, "trial_id", ids))
        total += base.num_rows
        rep += 1
    return task, pa.concat_tables(parts).slice(0, n)


def _time(fn, repeats: int = REPEATS) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def _executemany_floor(tb, path: str) -> float:
    """The floor of any row-by-row SQLite load from Python: executemany into a bare table."""
    import sqlite3

    names = ", ".join(f'"{c}"' for c in tb.column_names)
    con = sqlite3.connect(path)
    con.execute(f"CREATE TABLE t ({names})")
    t0 = time.perf_counter()
    cols = [tb.column(c).to_pylist() for c in tb.column_names]
    con.executemany(f"INSERT INTO t VALUES ({', '.join('?' * len(cols))})", zip(*cols, strict=True))
    con.commit()
    t = time.perf_counter() - t0
    con.close()
    return t


def _pg_server():
    path = pathlib.Path(__file__).resolve().parent.parent / "tests" / "support" / "postgres.py"
    spec = importlib.util.spec_from_file_location("vaplan_test_postgres", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.postgres_server()


def run() -> list[dict]:
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from vaplan.data import fit, import_file, open_store, write_events
    from vaplan.data.fit import FIT_COLUMNS

    task, tb = _events(N_EVENTS)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        csv_path, pq_path = os.path.join(d, "e.csv"), os.path.join(d, "e.parquet")
        write_events(tb, csv_path)
        write_events(tb, pq_path)
        floor = statistics.median(_executemany_floor(tb, os.path.join(d, f"floor{i}.db")) for i in range(REPEATS))
        counter = iter(range(1000))
        for name, path, base_fn in [("csv", csv_path, lambda: pcsv.read_csv(csv_path)),
                                    ("parquet", pq_path, lambda: pq.read_table(pq_path))]:
            base = _time(base_fn)

            def imp(path=path, name=name):
                with open_store(os.path.join(d, f"s-{name}-{next(counter)}.db")) as st:
                    s = import_file(st, path, task=task)
                    assert s.added == N_EVENTS, s

            t = _time(imp)
            rows.append({"benchmark": f"import 1M events from {name} (SQLite, validated vs skeleton)", "median_s": t,
                         "target": "<= 30 s", "baseline": f"pyarrow read alone {base:.2f} s; bare executemany {floor:.2f} s",
                         "ratio": t / floor, "note": "ratio vs bare executemany; one transaction, row-hash dedup, WAL"})
        db = os.path.join(d, "s-csv-0.db")

        def overlap():  # the same rows from another file: every row is a duplicate
            with open_store(db) as st:
                st.add_table(tb, file=f"<overlap {next(counter)}>")

        t = _time(overlap)
        rows.append({"benchmark": "re-import 1M already stored events (SQLite, all duplicates)", "median_s": t,
                     "target": "adds 0 rows", "baseline": None, "ratio": None, "note": "INSERT OR IGNORE on the unique row hash"})
        rows.extend(_fit_rows("SQLite", db, task, fit, open_store, FIT_COLUMNS))
        with _pg_server() as url:
            if url is None:
                rows.append({"benchmark": "PostgreSQL rows", "median_s": float("nan"), "target": "", "baseline": None,
                             "ratio": None, "note": "skipped: PostgreSQL binaries not installed"})
            else:
                import psycopg

                dbs = iter(range(1000))

                def fresh() -> str:
                    name = f"bench{next(dbs)}"
                    with psycopg.connect(url, autocommit=True) as c:
                        c.execute(f"CREATE DATABASE {name}")
                    return url.rsplit("/", 1)[0] + "/" + name

                for name, path in [("csv", csv_path), ("parquet", pq_path)]:
                    def pimp(path=path):
                        with open_store(fresh()) as st:
                            s = import_file(st, path, task=task)
                            assert s.added == N_EVENTS, s

                    t = _time(pimp, 1 if name == "csv" else REPEATS)
                    rows.append({"benchmark": f"import 1M events from {name} (PostgreSQL, loopback)", "median_s": t,
                                 "target": "<= 30 s", "baseline": None, "ratio": None,
                                 "note": "COPY into staging + INSERT ... ON CONFLICT DO NOTHING; fsync=off server"})
                pg = url.rsplit("/", 1)[0] + "/bench0"
                rows.extend(_fit_rows("PostgreSQL", pg, task, fit, open_store, FIT_COLUMNS))
    return rows


def _fit_rows(label, store, task, fit, open_store, fit_columns) -> list[dict]:
    with open_store(store) as st:
        full = _time(lambda: st.events())
        ev = st.events(columns=fit_columns)
        assert ev.num_rows == N_EVENTS
        fit_only = _time(lambda: fit(task, ev, warn=False))

        def end_to_end():
            fit(task, st.events(columns=fit_columns), warn=False)

        e2e = _time(end_to_end)
        th = _time(lambda: fit(task, st.events(columns=fit_columns), attribution="thesis", warn=False))
        floor = None
        if label == "SQLite":
            raw = st.engine.raw_connection()
            try:
                floor = _time(lambda: raw.cursor().execute("SELECT * FROM events ORDER BY id").fetchall())
            finally:
                raw.close()
    note = f"load all columns {full:.2f} s; fit alone {fit_only:.2f} s"
    return [
        {"benchmark": f"fit on 1M stored events, load + fit (local, {label})", "median_s": e2e, "target": "<= 10 s",
         "baseline": f"fetchall of the rows {floor:.2f} s" if floor else None, "ratio": e2e / floor if floor else None,
         "note": note},
        {"benchmark": f"fit on 1M stored events, load + fit (thesis, {label})", "median_s": th, "target": "<= 10 s",
         "baseline": None, "ratio": None, "note": ""},
    ]


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        print(r)
