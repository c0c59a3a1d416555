"""Runtime benchmarks: simulated subtask executions per second through the real executive, and the
N = 10,000 convergence check of every level of every bundled example.

Rows:
- ``runtime.executions_per_s.<task>``: one process, SimulatedModules, MemoryRecorder; target >= 20,000
  executions/s per core. Baseline: the same trials with events written to a SQLite journal
  (``durability="trial"``), ratio = in-memory / SQLite time.
- ``runtime.convergence.10k``: every level of the bundled examples at N = 10,000 trials; the note
  lists the largest |z| = |measured - E(start)| / stderr (must be <= 4.5).
"""

from __future__ import annotations

import pathlib
import statistics
import tempfile
import time

import vaplan
from vaplan.runtime import Executive, MemoryRecorder, SQLiteRecorder, VapPlus
from vaplan.sim import PolicySpec, SimulatedModules, simulate

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"
NAMES = ["disinfection", "disinfection_low_performer", "bin_picking_uncluttered", "bin_picking_cluttered",
         "pick_and_place_vap"]


def _rate(task, recorder_factory, trials=3000, repeats=5):
    times, n = [], 0
    for r in range(repeats):
        rec = recorder_factory()
        ex = Executive(task, VapPlus("optimal"), modules=SimulatedModules(task, seed=r), recorder=rec)
        t0 = time.perf_counter()
        n = sum(ex.run_trial(trial_index=i).n_events for i in range(trials))
        times.append((time.perf_counter() - t0) / n)
        if hasattr(rec, "close"):
            rec.close()
    return statistics.median(times), n


def run() -> list[dict]:
    rows = []
    tmp = tempfile.mkdtemp()
    for name in ("disinfection", "pick_and_place_vap"):
        task = vaplan.load_task(EXAMPLES / f"{name}.yaml")
        per_mem, n = _rate(task, MemoryRecorder)
        per_sql, _ = _rate(task, lambda: SQLiteRecorder(tempfile.mktemp(suffix=".db", dir=tmp),
                                                        durability="trial", recover=False))
        rows.append({"benchmark": f"runtime.executions_per_s.{name}", "median_s": per_mem,
                     "target": ">= 20000 executions/s per core (median_s <= 5e-5 per execution)",
                     "baseline": "same trials recorded into a SQLite journal", "ratio": per_sql / per_mem,
                     "note": f"{1 / per_mem:,.0f} executions/s in memory, {1 / per_sql:,.0f}/s into SQLite "
                             f"({n} executions per repeat)"})
    t0 = time.perf_counter()
    worst, runs = 0.0, 0
    for name in NAMES:
        task = vaplan.load_task(EXAMPLES / f"{name}.yaml")
        for lv in vaplan.levels(task).levels:
            r = simulate(task, PolicySpec("level", lv.level), trials=10_000, seed=lv.level)
            worst = max(worst, abs(r.z) if r.z is not None else float("inf"))
            runs += 1
    rows.append({"benchmark": "runtime.convergence.10k", "median_s": time.perf_counter() - t0,
                 "target": "|measured - E(start)| <= 4.5 stderr on every level", "baseline": None, "ratio": None,
                 "note": f"{runs} levels x 10,000 trials, max |z| = {worst:.2f} ({'ok' if worst <= 4.5 else 'FAIL'})"})
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
