"""``vaplan study`` on a study of the thesis' size: the disinfection task (Ch. 5) with 15 operators on
the sampled cell, 3 data rounds of its 5 data plans, every VAP+ level 3 times each (40 trials per
operator, 600 in all), piloted once into ``bench-results/study-15/`` (reused while complete).

Rows, each against a baseline measured in the same run:

- ``study status``: open the study (protocol, task, ledger) and count every operator's trials,
  against reading the protocol alone (what every command pays);
- the Study page's poll: every operator's next trial, against ``status``;
- ``study report`` without the PDF: every table, the exports and the data dictionary, against
  fitting the same store directly (the data phase's events through ``fit_modules``, the ladder,
  and ``compare`` on the validation events: the report's own heaviest numbers);
- the pilot per trial (a fresh one-operator study, its 16 training and data trials): the ledger, the schedule and the
  questionnaires on top of the executive, against the same trials through the executive and the
  recorder alone.

Targets (quiet machine): status <= 0.5 s, report <= 10 s, pilot overhead <= 1.5x.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import statistics
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
N_OPERATORS = int(os.environ.get("VAPLAN_BENCH_STUDY_OPERATORS", "15"))
REPEATS = int(os.environ.get("VAPLAN_BENCH_STUDY_REPEATS", "5"))


def _time(fn, repeats: int = REPEATS) -> float:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def _init(d: str, operators: int, *extra: str) -> None:
    from vaplan.cli import main

    code = main(["study", "init", d, "--task", "disinfection", "--cell", "sampled", "--operators", str(operators),
                 "--force", *extra])
    assert code == 0, code


def study_dir() -> tuple[str, float | None]:
    """The piloted study (built when missing or incomplete); the pilot's wall time when built now."""
    from vaplan.study import open_study
    from vaplan.study.run import pilot

    d = str(ROOT / "bench-results" / f"study-{N_OPERATORS}")
    if os.path.exists(os.path.join(d, "study.yaml")):
        with open_study(d) as st:
            if st.status()["complete"]:
                return d, None
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(os.path.dirname(d), exist_ok=True)
    _init(d, N_OPERATORS)
    with open_study(d) as st:
        t0 = time.perf_counter()
        pilot(st)
        return d, time.perf_counter() - t0


def _fit_directly(d: str) -> None:
    """The baseline of the report: fit the store's data trials and compare the validation trials."""
    import pyarrow as pa
    import pyarrow.compute as pc

    import vaplan
    from vaplan.data import compare, open_store
    from vaplan.sim.phases import fit_modules
    from vaplan.study import load_protocol

    task = load_protocol(d).task
    with open_store(os.path.join(d, "trials.db"), create=False) as s:
        ev = s.events()
    ids = ev.column("trial_id")
    data = ev.filter(pc.match_substring(ids, "-data-"))
    val = ev.filter(pc.match_substring(ids, "-validation-"))
    fitted, _pooled, _ = fit_modules(task, data)
    vaplan.levels(fitted)
    compare(fitted, val.filter(pc.invert(pc.is_null(val.column("level"))))
            if val.num_rows else pa.table({}))


def _pilot_rows() -> list[dict]:
    from vaplan.runtime import Executive, FailureHandling, open_recorder
    from vaplan.sim.trial_runner import TrialBatch
    from vaplan.study import open_study
    from vaplan.study.run import failure_caps, pilot, simulated_modules

    n = 16  # the training trial and the 15 data trials (3 rounds of 5 plans): the same plans both ways
    with tempfile.TemporaryDirectory() as tmp:
        def with_study():
            d = tempfile.mkdtemp(dir=tmp)
            _init(d, 1, "--training", "1", "--rounds", "3")
            with open_study(d) as st:
                t0 = time.perf_counter()
                got = pilot(st, limit=n)
                assert got["trials"] == n
                return time.perf_counter() - t0

        def bare():
            d = tempfile.mkdtemp(dir=tmp)
            _init(d, 1, "--training", "1", "--rounds", "3")
            with open_study(d) as st:
                slots = [s for s in st.slots["op1"] if s.phase != "validation"]
                assert len(slots) == n
                proto = st.protocol
                mods = simulated_modules(proto, seed=proto.seed)
                rec = open_recorder(os.path.join(d, "bare.db"), durability="trial")
                retries, failures = failure_caps(proto.cell)
                t0 = time.perf_counter()
                for s in slots:
                    auto = proto.plans[s.plan]
                    ex = Executive(proto.task, TrialBatch(spec=("plan", auto)).policy(proto.task), modules=mods,
                                   recorder=rec, failure=FailureHandling(max_retries=retries, max_failures=failures))
                    ex.run_trial(trial_id=s.trial_id, operator_id="op1", condition=proto.condition,
                                 trial_index=s.trial_index)
                    ex.close()
                wall = time.perf_counter() - t0
                rec.close()
                return wall

        base = statistics.median(bare() for _ in range(3))
        t = statistics.median(with_study() for _ in range(3))
    return [{"benchmark": f"study pilot per trial (sampled cell, disinfection, {n} training and data trials of one operator)",
             "median_s": t / n, "target": "<= 1.5x bare", "baseline": f"executive + recorder alone {base / n:.4f} s",
             "ratio": t / base, "note": "ledger, schedule, fit between phases and simulated answers on top"}]


def run() -> list[dict]:
    from vaplan.study import load_protocol, open_study
    from vaplan.study.report import write_report

    os.environ.setdefault("VAPLAN_PDF", "none")
    d, built = study_dir()
    with open_study(d) as st:
        trials = sum(o["trials_done"] for o in st.status()["operators"])
    size = f"{N_OPERATORS} operators, {trials} trials"
    rows = []
    if built is not None:
        rows.append({"benchmark": f"study pilot ({size}; built now)", "median_s": built, "target": "",
                     "baseline": "", "ratio": None, "note": f"{built / trials * 1000:.1f} ms per trial; one run"})

    def status():
        with open_study(d) as st:
            st.status()

    base = _time(lambda: load_protocol(d))
    t = _time(status)
    rows.append({"benchmark": f"study status ({size})", "median_s": t, "target": "<= 0.5 s",
                 "baseline": f"load the protocol alone {base:.3f} s", "ratio": t / base,
                 "note": "open_study + status(): protocol, task, schedules, ledger"})
    with open_study(d) as st:
        ops = list(st.protocol.operators)
        poll = _time(lambda: [st.next_trial(op) for op in ops])
        stat = _time(st.status)
    rows.append({"benchmark": f"Study page poll: every operator's next trial ({size})", "median_s": poll,
                 "target": "", "baseline": f"status() {stat:.4f} s", "ratio": poll / stat,
                 "note": "next_trial per operator on an open study"})
    base = _time(lambda: _fit_directly(d), repeats=3)

    def report():
        with open_study(d) as st:
            write_report(st, pdf=False)

    report()  # once untimed: the first report imports what the baseline does not (diagnostics, Parquet)
    t = _time(report, repeats=3)
    rows.append({"benchmark": f"study report, no PDF ({size})", "median_s": t, "target": "<= 10 s",
                 "baseline": f"fit + ladder + compare on the store directly {base:.2f} s", "ratio": t / base,
                 "note": "every table (pooled and 15 per-operator fits), CSV/Parquet exports, data dictionary"})
    rows += _pilot_rows()
    return rows


if __name__ == "__main__":
    for r in run():
        print(r)
