"""Trial-data benchmarks: import 1,000,000 events from CSV and Parquet (<= 30 s), fit on 1,000,000
events (<= 10 s). Baselines, measured in the same run: reading the file with pyarrow alone (import)
and loading the events from the store (fit)."""

from __future__ import annotations

import os
import statistics
import tempfile
import time

N_EVENTS = 1_000_000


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


def _time(fn, repeats: int = 1) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def run() -> list[dict]:
    import pyarrow.csv as pcsv
    import pyarrow.parquet as pq

    from vaplan.data import fit, import_file, open_store, write_events

    task, tb = _events(N_EVENTS)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        csv_path, pq_path = os.path.join(d, "e.csv"), os.path.join(d, "e.parquet")
        write_events(tb, csv_path)
        write_events(tb, pq_path)
        for name, path, base_fn in [("csv", csv_path, lambda: pcsv.read_csv(csv_path)),
                                    ("parquet", pq_path, lambda: pq.read_table(pq_path))]:
            base = _time(base_fn, 3)
            counter = iter(range(100))

            def imp(path=path, counter=counter, name=name):
                with open_store(os.path.join(d, f"s-{name}-{next(counter)}.db")) as st:
                    s = import_file(st, path, task=task)
                    assert s.added == N_EVENTS, s

            t = _time(imp, 1)
            rows.append({"benchmark": f"import 1M events from {name} (SQLite, validated vs skeleton)", "median_s": t,
                         "target": "<= 30 s", "baseline": f"pyarrow read alone {base:.2f} s", "ratio": t / base,
                         "note": "one transaction, row-hash dedup, WAL"})
        with open_store(os.path.join(d, "s-csv-0.db")) as st:
            load = _time(lambda: st.events(), 1)
            ev = st.events()
        t = _time(lambda: fit(task, ev, warn=False), 3)
        rows.append({"benchmark": "fit on 1M events (local attribution)", "median_s": t, "target": "<= 10 s",
                     "baseline": f"store.events() load {load:.2f} s", "ratio": t / load, "note": "vectorised numpy"})
        t = _time(lambda: fit(task, ev, attribution="thesis", warn=False), 3)
        rows.append({"benchmark": "fit on 1M events (thesis attribution)", "median_s": t, "target": "<= 10 s",
                     "baseline": None, "ratio": None, "note": ""})
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        print(r)
