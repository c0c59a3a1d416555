"""Several conditions in one study: every operator runs the protocol's phases under each condition
(the conditions' order counterbalanced across operators, each condition's phases in the protocol's
order), every trial stored with its condition, fitted and reported per condition; a pooled fit
that waits for the other operators' data never stalls an operator who has another condition to run."""

from __future__ import annotations

import json
from collections import Counter

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hst

from support import require_module
from vaplan.cli import main
from vaplan.data import open_store
from vaplan.study import open_study, parse_protocol, schedule
from vaplan.study.run import pilot, run_slot, simulated_modules

require_module("pyarrow")

CONDS = ("bright", "dim")


@pytest.fixture
def two(make_study, capsys):
    d = make_study("--training", "1", "--rounds", "1", "--validation-trials", "1", "--levels", "0,2",
                   "--conditions", ",".join(CONDS))
    capsys.readouterr()
    return d


def test_init_writes_the_conditions_and_they_round_trip(two):
    doc = yaml.safe_load((two / "study.yaml").read_text())
    assert doc["conditions"] == list(CONDS) and doc["condition_order"] == "latin" and "condition" not in doc
    with open_study(two) as st:
        assert st.protocol.conditions == CONDS
        again = parse_protocol(st.protocol.to_dict(), task=st.protocol.task)
        assert again.conditions == CONDS and again.to_dict() == st.protocol.to_dict()


@pytest.mark.parametrize(("change", "place", "words"), [
    (lambda d: d.update(condition="x"), "conditions", "not both"),
    (lambda d: d.update(conditions=["bright", "bright"]), "conditions[1]", "condition 'bright' twice"),
    (lambda d: d.update(conditions=[]), "conditions", "must be a non-empty list"),
    (lambda d: d.update(conditions=["bright", 3]), "conditions[1]", "must be a non-empty text"),
    (lambda d: d.update(condition_order="abab"), "condition_order", "must be one of latin, random"),
])
def test_a_bad_condition_list_is_one_line(two, capsys, change, place, words):
    doc = yaml.safe_load((two / "study.yaml").read_text())
    change(doc)
    (two / "study.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    assert main(["study", "status", str(two)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and place in err and words in err, err


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(k=hst.integers(2, 4), rows=hst.integers(1, 2), order=hst.sampled_from(["latin", "random"]))
def test_each_operator_runs_every_condition_its_phases_in_order(two, k, rows, order):
    with open_study(two) as st:
        base = st.protocol.to_dict()
    conds = [f"c{i}" for i in range(k)]
    n_ops = (2 * k if k % 2 else k) * rows  # whole Latin squares
    doc = {**base, "conditions": conds, "condition_order": order, "operators": [f"op{i + 1}" for i in range(n_ops)]}
    with open_study(two) as st:
        p = parse_protocol(doc, task=st.protocol.task)
    firsts = Counter()
    for op in p.operators:
        ss = schedule(p, op)
        seen = list(dict.fromkeys(s.condition for s in ss))
        assert sorted(seen) == sorted(conds)  # every condition, one stretch each
        for c in conds:
            mine = [s for s in ss if s.condition == c]
            assert [s.phase for s in mine] == sorted((s.phase for s in mine),
                                                     key=["training", "data", "validation"].index)
            assert all(s.block.startswith(f"{c}:") for s in mine)
        firsts.update(enumerate(seen))
        assert len({s.trial_id for s in ss}) == len(ss)
    if order == "latin":  # every condition in every position equally often
        assert set(firsts.values()) == {n_ops // k}


def test_the_pilot_stores_fits_and_reports_each_condition_apart(two):
    with open_study(two) as st:
        res = pilot(st)
        assert st.status()["complete"] and res["trials"] == sum(len(ss) for ss in st.slots.values())
        slots = {s.trial_id: s for ss in st.slots.values() for s in ss}
        done = [a for a in st.attempts() if a["state"] == "done"]
        assert {a["condition"] for a in done} == set(CONDS)
        assert all(a["condition"] == slots[a["trial_id"]].condition for a in done)
        fit = json.loads((two / "fit.json").read_text())
        assert sorted(fit["conditions"]) == sorted(CONDS) and "pooled" not in fit
        for c in CONDS:
            sec = fit["conditions"][c]["pooled"]
            assert sec["task"] == f"fitted-{c}.yaml" and (two / sec["task"]).exists()
            data_ids = {a["run_id"] for a in done if a["phase"] == "data" and a["condition"] == c}
            assert sec["trials"] == len(data_ids)
            for a in done:  # a validation trial ran its level's plan of its own condition's fit
                if a["phase"] == "validation" and a["condition"] == c:
                    assert (a["autonomous"] or "").split(",") == (sec["levels"][a["level"]]["autonomous"] or [""])
    with open_store(two / "trials.db", create=False) as s:
        ev = s.events().to_pylist()
    run_cond = {a["run_id"]: a["condition"] for a in done}
    assert all(e["condition"] == run_cond[e["trial_id"]] for e in ev)
    from vaplan.study.report import write_report

    with open_study(two) as st:
        rep = write_report(st, pdf=False)["numbers"]
    assert sorted(rep["by_condition"]) == sorted(CONDS) and len(rep["trials"]) == len(done)
    for c in CONDS:
        part = rep["by_condition"][c]
        assert {t["condition"] for t in part["trials"]} == {c}
        assert part["levels"]["pooled"]["levels"] and set(part["workload"]) == {"0", "2"}
    csv = (two / "trials.csv").read_text().splitlines()
    assert csv[0] == "operator,phase,plan,level,trial_index,cost,outcome,condition"
    assert {line.rsplit(",", 1)[1] for line in csv[1:]} == set(CONDS)
    html = (two / "report.html").read_text()
    assert all(f"Condition {c}" in html for c in CONDS)
    assert main(["study", "status", str(two), "--json"]) == 0


def test_a_waiting_fit_lets_the_operator_go_on_with_the_next_condition(two):
    """Sessions as the Study page runs them (each operator's next trial in turn, op1 first): op1's
    validation under the first condition waits for op2's data there, so op1 runs their second
    condition meanwhile; the study completes."""
    from vaplan.runtime import open_recorder

    with open_study(two) as st:
        proto = st.protocol
        mods = simulated_modules(proto, seed=0)
        rec = open_recorder(st.path("trials.db"), durability="trial")
        order = []
        try:
            for _ in range(200):
                moved = False
                for op in proto.operators:
                    while True:
                        nxt = st.next_trial(op)
                        if nxt.questionnaires:
                            for q in nxt.questionnaires:
                                st.answer(op, nxt.block, q, dict.fromkeys(
                                    ["mental", "physical", "temporal", "performance", "effort", "frustration"], 50))
                            continue
                        if nxt.slot is None:
                            break
                        run_slot(st, nxt.slot, mods, rec)
                        order.append((op, nxt.slot.condition, nxt.slot.phase))
                        moved = True
                if not moved:
                    break
        finally:
            rec.close()
        assert st.status()["complete"]
    first = next(s.condition for s in st.slots["op1"])
    # op1 ran data under the other condition before validating the first (whose fit waited for op2)
    i_other = next(i for i, o in enumerate(order) if o[0] == "op1" and o[1] != first)
    i_val = next(i for i, o in enumerate(order) if o[0] == "op1" and o[1] == first and o[2] == "validation")
    assert i_other < i_val
