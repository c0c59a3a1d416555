"""A study's sessions: the pilot on the sampled cell into the study's own store, the ledger against
the store (every done attempt is one stored trial, tagged as its slot), resuming after a crash (the
cut-short attempt marked, never counted, its slot run again), the fit rules, consent and the
questionnaires."""

from __future__ import annotations

import json

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as hst

import vaplan
from support import require_module
from vaplan.cli import main
from vaplan.data import open_store
from vaplan.errors import InputError
from vaplan.study import open_study
from vaplan.study.run import pilot

require_module("pyarrow")


def _stored_trials(d):
    with open_store(d / "trials.db", create=False) as st:
        ev = st.events().to_pylist()
    out = {}
    for e in ev:
        out.setdefault(e["trial_id"], []).append(e)
    return out


def _check_ledger_against_store(study, d):
    trials = _stored_trials(d)
    done = study.done()
    by_id = {s.trial_id: s for ss in study.slots.values() for s in ss}
    for tid, att in done.items():
        rows = trials[att["run_id"]]
        s = by_id[tid]
        assert {(e["operator"], e["condition"], e["trial_index"]) for e in rows} == {
            (s.operator, study.protocol.condition, s.trial_index)}
        # the trial's cost is its executions' time plus the failure costs the task charges (15 s each)
        spent = sum(e["end"] - e["start"] for e in rows if e["mode"] != "hold")
        charged = (att["cost"] - spent) / 15
        assert charged == pytest.approx(round(charged), abs=1e-6) and round(charged) >= 0
        if s.phase == "validation":
            assert {e["level"] for e in rows} == {s.level}
    return trials


def test_the_pilot_runs_the_protocol_into_the_study_store(tiny, capsys):
    assert main(["study", "pilot", str(tiny), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "pilot:" in out and "session length" in out
    with open_study(tiny) as st:
        status = st.status()
        assert status["complete"]
        assert all(o["trials_done"] == o["trials_planned"] for o in status["operators"])
        trials = _check_ledger_against_store(st, tiny)
        assert len(trials) == sum(o["trials_planned"] for o in status["operators"])
        fit = json.loads((tiny / "fit.json").read_text())["pooled"]
        # a validation trial ran its level's plan of the pooled fit
        for a in st.attempts():
            if a["phase"] == "validation":
                assert a["autonomous"].split(",") if a["autonomous"] else [] == fit["levels"][a["level"]]["autonomous"]
        # the fit is of the data phase's trials only, from the store
        data_ids = {a["run_id"] for a in st.attempts() if a["phase"] == "data"}
        assert fit["trials"] == len(data_ids)
        fitted = vaplan.load_task(str(tiny / "fitted.yaml"))
        assert [lv.expected_cost for lv in vaplan.levels(fitted).levels] == pytest.approx(
            [lv["expected_cost"] for lv in fit["levels"]])
    assert main(["study", "status", str(tiny), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["complete"] is True


def test_a_crash_loses_nothing_and_counts_nothing_twice(tiny):
    with open_study(tiny) as st:
        first = pilot(st, limit=5)
        assert first["trials"] == 5
        slot = next(s for s in st.slots["op2"] if s.trial_id not in st.done())
        st.begin(slot, ())  # a trial that started and never ended: the process died
    with open_study(tiny) as st:
        assert st.status()["operators"][1]["trials_done"] == sum(s.trial_id in st.done() for s in st.slots["op2"])
        again = pilot(st)
        assert again["interrupted"] == 1 and again["skipped"] == 5
        assert st.status()["complete"]
        atts = st.attempts()
        cut = [a for a in atts if a["state"] == "interrupted"]
        assert [a["trial_id"] for a in cut] == [slot.trial_id]
        redo = [a for a in atts if a["trial_id"] == slot.trial_id and a["state"] == "done"]
        assert len(redo) == 1 and redo[0]["run_id"] == f"{slot.trial_id}~2"
        trials = _check_ledger_against_store(st, tiny)
        planned = sum(len(ss) for ss in st.slots.values())
        assert len(st.done()) == planned and len(trials) == planned  # the cut-short attempt never reached the store


def test_per_operator_fits_price_each_operators_levels(make_study):
    d = make_study("--training", "0", "--rounds", "1", "--validation-trials", "1", "--fit", "per_operator")
    with open_study(d) as st:
        pilot(st)
        doc = json.loads((d / "fit.json").read_text())
        assert doc.get("pooled") is None and sorted(doc["operators"]) == ["op1", "op2"]
        for a in st.attempts():
            if a["phase"] == "validation":
                want = doc["operators"][a["operator"]]["levels"][a["level"]]["autonomous"]
                assert (a["autonomous"] or "").split(",") == (want or [""])
        assert (d / "fitted-op1.yaml").exists() and (d / "fitted-op2.yaml").exists()


def test_pooled_validation_waits_for_every_operators_data(tiny):
    with open_study(tiny) as st:
        st.sign_in("op1", consent=True)
        while (n := st.next_trial("op1")).slot is not None and n.slot.phase != "validation":
            from vaplan.runtime import open_recorder
            from vaplan.study.run import run_slot, simulated_modules

            rec = open_recorder(str(tiny / "trials.db"), durability="trial")
            run_slot(st, n.slot, simulated_modules(st.protocol, seed=0), rec)
            rec.close()
        assert n.slot is None and "op2" in n.waiting


def test_consent_and_questionnaires(tiny):
    with open_study(tiny) as st:
        with pytest.raises(InputError, match="consent"):
            st.sign_in("op1", consent=False)
        with pytest.raises(InputError, match="unknown operator"):
            st.sign_in("op9", consent=True)
        st.sign_in("op1", consent=True)
        assert st.consented("op1") and not st.consented("op2")
        pilot(st, answers=False)
        nxt = st.next_trial("op1")
        first = next(s for s in st.slots["op1"] if s.phase == "validation" and s.last_of_block)
        assert nxt.slot is None and nxt.questionnaires == ("nasa-tlx",) and nxt.block == first.block
        with pytest.raises(InputError, match="multiple of 5"):
            st.answer("op1", nxt.block, "nasa-tlx", {"mental": 52, "physical": 10, "temporal": 40,
                                                      "performance": 20, "effort": 60, "frustration": 30})
        with pytest.raises(InputError, match="nasa-tlx.physical: not answered"):
            st.answer("op1", nxt.block, "nasa-tlx", {"mental": 50})
        st.answer("op1", nxt.block, "nasa-tlx", {"mental": 50, "physical": 10, "temporal": 40, "performance": 20,
                                                 "effort": 60, "frustration": 30})
        got = {a["item"]: a["value"] for a in st.answers() if a["block"] == nxt.block}
        assert got["raw_tlx"] == 35.0 and len(got) == 7
        assert st.next_trial("op1").block != nxt.block


def test_a_ros_protocol_refuses_the_pilot(tiny, capsys):
    doc = yaml.safe_load((tiny / "study.yaml").read_text())
    doc["cell"] = "ros1"
    (tiny / "study.yaml").write_text(yaml.safe_dump(doc))
    assert main(["study", "pilot", str(tiny)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ROS 1" in err and "cell" in err


def test_the_both_rule_runs_the_pooled_plans_and_fits_every_operator(make_study, capsys):
    d = make_study("--training", "0", "--rounds", "1", "--validation-trials", "1", "--fit", "both")
    with open_study(d) as st:
        pilot(st)
        doc = json.loads((d / "fit.json").read_text())
        assert doc["pooled"] is not None and sorted(doc["operators"]) == ["op1", "op2"]
        for a in st.attempts():
            if a["phase"] == "validation":
                assert (a["autonomous"] or "").split(",") == (doc["pooled"]["levels"][a["level"]]["autonomous"] or [""])
    capsys.readouterr()
    assert main(["study", "fit", str(d)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"pooled: optimal level {doc['pooled']['optimal_level']}") and "op2: optimal level" in out


def test_likert_items_are_asked_and_checked(tiny):
    doc = yaml.safe_load((tiny / "study.yaml").read_text())
    doc["likert"] = [{"id": "trust", "text": "I trusted the robot.", "scale": 5}]
    doc["phases"][0]["questionnaires"] = ["likert"]  # after the training block
    (tiny / "study.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    with open_study(tiny) as st:
        pilot(st, limit=2, answers=False)
        nxt = st.next_trial("op1")
        assert nxt.slot is None and nxt.questionnaires == ("likert",) and nxt.block == "training"
        with pytest.raises(InputError, match=r"likert.trust: must be an integer in \[1, 5\]"):
            st.answer("op1", "training", "likert", {"trust": 6})
        with pytest.raises(InputError, match="unknown item 'mood'"):
            st.answer("op1", "training", "likert", {"trust": 4, "mood": 2})
        st.answer("op1", "training", "likert", {"trust": 4})
        assert st.next_trial("op1").slot.phase == "data"
        assert [(a["form"], a["item"], a["value"]) for a in st.answers()] == [("likert", "trust", 4.0)]


def test_init_takes_a_bundled_example_and_keeps_an_existing_protocol(tmp_path, capsys):
    d = tmp_path / "s"
    args = ["study", "init", str(d), "--task", "bin_picking_uncluttered", "--cell", "uncluttered", "--operators", "3"]
    assert main(args) == 0
    doc = yaml.safe_load((d / "study.yaml").read_text())
    assert doc["condition"] == "uncluttered" and doc["operators"] == ["op1", "op2", "op3"]
    assert doc["phases"][2]["levels"] == "all" or doc["phases"][2]["levels"] == list(range(6))
    capsys.readouterr()
    assert main(args) == 2
    assert "already has a study.yaml" in capsys.readouterr().err
    assert main([*args, "--force", "--rounds", "2"]) == 0
    assert yaml.safe_load((d / "study.yaml").read_text())["phases"][1]["rounds"] == 2


def test_the_pilot_answers_every_owed_form_with_the_workload_model(tiny):
    with open_study(tiny) as st:
        pilot(st, limit=7)  # cut short, then resumed: every finished block answered once
        pilot(st)
        blocks = {(s.operator, s.block) for ss in st.slots.values() for s in ss if s.phase == "validation"}
        got = {}
        for a in st.answers():
            got.setdefault((a["operator"], a["block"]), {})[a["item"]] = a["value"]
        assert set(got) == blocks
        for items in got.values():
            assert len(items) == 7 and items["raw_tlx"] == pytest.approx(
                sum(v for k, v in items.items() if k != "raw_tlx") / 6)
        assert all(st.next_trial(op).slot is None and not st.next_trial(op).questionnaires for op in st.slots)
    from vaplan.study.report import write_report

    with open_study(tiny) as st:
        rep = write_report(st, pdf=False)
    assert set(rep["numbers"]["workload"]) == {"0", "2"}


@settings(max_examples=30, deadline=None)
@given(hst.floats(0, 1), hst.floats(0, 1), hst.floats(0.2, 3), hst.floats(0, 1), hst.integers(0, 10**6))
def test_the_workload_model_rises_with_the_manual_share(m1, m2, r, f, seed):
    import random

    from vaplan.study.questionnaires import raw_tlx, simulated_answers

    lo, hi = sorted((m1, m2))

    def mean_tlx(m):
        rng = random.Random(seed)
        return sum(raw_tlx(simulated_answers(None, "nasa-tlx", operator="op1", manual_share=m, time_ratio=r,
                                             failure_share=f, rng=rng)) for _ in range(40)) / 40

    # the centre rises 50 points over the share (minus the noise's 5-point steps and clipping)
    assert mean_tlx(hi) >= mean_tlx(lo) - 3
