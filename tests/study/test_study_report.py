"""``vaplan study report``: the exports (columns, one row per done trial, CSV == Parquet), and the
report's numbers against a fit computed directly from the trial store; the power and interval
formulas against scipy."""

from __future__ import annotations

import csv
import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

import vaplan
from support import require_module
from vaplan.cli import main
from vaplan.study import open_study
from vaplan.study.report import TRIAL_COLUMNS, n_for_power, power, wilson

pa = require_module("pyarrow")
pq = require_module("pyarrow.parquet")


@pytest.fixture
def reported(tiny, monkeypatch, capsys):
    monkeypatch.setenv("VAPLAN_PDF", "none")
    assert main(["study", "pilot", str(tiny), "--quiet"]) == 0
    with open_study(tiny) as stu:
        block = next(s.block for s in stu.slots["op1"] if s.phase == "validation" and s.last_of_block)
        stu.answer("op1", block, "nasa-tlx", {"mental": 50, "physical": 10, "temporal": 40, "performance": 20,
                                              "effort": 60, "frustration": 30})
    assert main(["study", "report", str(tiny)]) == 0
    err = capsys.readouterr().err
    assert "report.pdf not written" in err
    return tiny, block


def _store_events(d, run_ids):
    from vaplan.data import open_store

    with open_store(d / "trials.db", create=False) as s:
        ev = s.events()
    import pyarrow.compute as pc

    return ev.filter(pc.is_in(ev.column("trial_id"), value_set=pa.array(sorted(run_ids))))


def test_the_exports_have_one_row_per_done_trial(reported):
    d, _ = reported
    with open(d / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open_study(d) as stu:
        done = stu.done()
        planned = sum(o["trials_planned"] for o in stu.status()["operators"])
    assert len(rows) == len(done) == planned
    assert tuple(rows[0]) == TRIAL_COLUMNS
    t = pq.read_table(d / "trials.parquet")
    assert tuple(t.column_names) == TRIAL_COLUMNS and t.num_rows == len(rows)
    assert t.schema.field("level").type == pa.int64() and t.schema.field("cost").type == pa.float64()
    for r, p in zip(rows, t.to_pylist(), strict=True):
        assert r["operator"] == p["operator"] and r["phase"] == p["phase"] and float(r["cost"]) == p["cost"]
        assert (r["level"] == "") == (p["level"] is None) == (p["phase"] != "validation")
    assert sorted(float(r["cost"]) for r in rows) == sorted(x["cost"] for x in done.values())
    text = (d / "trials.md").read_text()
    assert all(f"`{c}`" in text for c in TRIAL_COLUMNS)
    ans = pq.read_table(d / "answers.parquet").to_pylist()
    assert {a["item"] for a in ans} == {"mental", "physical", "temporal", "performance", "effort", "frustration",
                                        "raw_tlx"}
    html = (d / "report.html").read_text()
    for words in ("Table 5.1 / 6.2", "Table 5.2 / 6.3", "Tables 5.5 / 5.6", "low performer", "Workload",
                  "Session length", "Power"):
        assert words in html


def test_the_report_tables_match_a_fit_made_from_the_store(reported):
    from vaplan.sim.phases import fit_modules

    d, block = reported
    n = json.loads((d / "report.json").read_text())
    with open_study(d) as stu:
        atts = [a for a in stu.attempts() if a["state"] == "done"]
        task = stu.protocol.task
    data = _store_events(d, {a["run_id"] for a in atts if a["phase"] == "data"})
    _, pooled, _ = fit_modules(task, data)
    for r in n["modules"]["pooled"]:
        got = pooled.get((r["subtask"], r["mode"]))
        if got is None:
            assert r["n"] == 0
            continue
        assert r["n"] == got["n"] and r["success"] == pytest.approx(got["p"]) and r["time"] == pytest.approx(got["cost"])
        assert r["success_ci"][0] <= r["success"] <= r["success_ci"][1]
    for op in ("op1", "op2"):
        ev = _store_events(d, {a["run_id"] for a in atts if a["phase"] == "data" and a["operator"] == op})
        f, _, _ = fit_modules(task, ev)
        row = next(r for r in n["per_operator"] if r["operator"] == op)
        assert row["optimal_level"] == vaplan.levels(f).optimal_level
        assert row["low_performer"] == (row["optimal_level"] != n["pooled_optimum"]["level"])
        assert row["E"] >= -1e-9  # the own optimum is never dearer than the pooled plan
    # measured per level: the validation trials' mean cost; predicted: the pooled fit's ladder
    fit = json.loads((d / "fit.json").read_text())["pooled"]
    for r in n["levels"]["pooled"]["levels"]:
        costs = [a["cost"] for a in atts if a["phase"] == "validation" and a["level"] == r["level"]]
        assert r["n"] == len(costs) == 4 and r["measured"] == pytest.approx(sum(costs) / len(costs))
        assert r["predicted"] == pytest.approx(fit["levels"][r["level"]]["expected_cost"])
    level = int(block.removeprefix("validation-level"))
    with open_study(d) as stu:
        tlx = [a["value"] for a in stu.answers() if a["item"] == "raw_tlx"
               and a["block"] == f"validation-level{level}"]
    assert 35.0 in tlx and len(tlx) == 2  # op1's answer replaced the pilot's; op2's is the pilot's
    got = n["workload"][str(level)]["nasa-tlx:raw_tlx"]
    assert got["n"] == 2 and got["mean"] == pytest.approx(sum(tlx) / 2)
    (pw,) = n["power"]
    assert pw["levels"] == [0, 2] and pw["n"] == [4, 4]
    for op, s in n["session"]["operators"].items():
        assert s["trial_time"] == pytest.approx(sum(a["cost"] for a in atts if a["operator"] == op))


@given(k=st.integers(0, 50), extra=st.integers(0, 50))
def test_wilson_is_scipys(k, extra):
    from scipy.stats import binomtest

    n = k + extra
    if n == 0:
        assert wilson(0, 0) == (None, None)
        return
    ci = binomtest(k, n).proportion_ci(method="wilson")
    assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-9)


@given(d=st.floats(0.5, 100), s1=st.floats(0.5, 100), s2=st.floats(0.5, 100))
def test_n_for_80_is_the_first_n_with_80_percent_power(d, s1, s2):
    n = n_for_power(d, s1, s2)
    assert power(d, s1, s2, n, n) >= 0.8 - 1e-12
    if n > 2:
        assert power(d, s1, s2, n - 1, n - 1) < 0.8
    assert power(d, s1, s2, n + 5, n + 5) >= power(d, s1, s2, n, n)


def test_power_is_a_two_sided_z_test():
    from scipy.stats import norm

    d, s, n = 5.0, 8.0, 12
    se = math.sqrt(2 * s * s / n)
    want = norm.cdf(d / se - norm.ppf(0.975)) + norm.cdf(-d / se - norm.ppf(0.975))
    assert power(d, s, s, n, n) == pytest.approx(want)
