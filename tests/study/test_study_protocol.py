"""``study.yaml``: what ``vaplan study init`` writes, its round trip, the data plans it derives, and
the protocol's bad inputs as one-line errors naming the file and the key path (exit 2)."""

from __future__ import annotations

import itertools
import json

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.cli import main
from vaplan.sim.disinfection.door_experiment import uncovered_transitions
from vaplan.study import data_plans, dump_protocol, load_protocol, parse_protocol
from vaplan.testing import TOY_TASKS, random_task_dict


def test_init_writes_the_protocol_and_status_reads_it(tiny, capsys):
    doc = yaml.safe_load((tiny / "study.yaml").read_text())
    assert doc["format"] == "vaplan-study/1" and doc["cell"] == "sampled"
    assert doc["operators"] == ["op1", "op2"]
    assert [p["name"] for p in doc["phases"]] == ["training", "data", "validation"]
    assert doc["phases"][2]["levels"] == [0, 2] and doc["phases"][2]["trials"] == 2
    assert (tiny / "task.yaml").read_text() == TOY_TASKS["pick"]
    assert main(["study", "status", str(tiny), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    plans = len(doc["phases"][1]["plans"])
    assert got == {"complete": False, "operators": [{"id": f"op{i}", "trials_done": 0,
                                                     "trials_planned": 1 + plans + 2 * 2} for i in (1, 2)]}
    assert main(["study", "status", str(tiny)]) == 0
    text = capsys.readouterr().out
    assert "op1: 0/" in text and "next training manual trial 1" in text


def test_the_protocol_round_trips(tiny):
    p = load_protocol(tiny)
    again = parse_protocol(yaml.safe_load(dump_protocol(p)), task=p.task)
    assert again.to_dict() == p.to_dict()


def test_init_refuses_a_level_the_task_does_not_have(tmp_path, capsys):
    task = tmp_path / "pick.yaml"
    task.write_text(TOY_TASKS["pick"])
    code = main(["study", "init", str(tmp_path / "s"), "--task", str(task), "--cell", "sampled", "--operators", "2",
                 "--levels", "0,7"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "--levels" in err and "no level 7" in err


def _edit(d, change):
    doc = yaml.safe_load((d / "study.yaml").read_text())
    change(doc)
    (d / "study.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))


@pytest.mark.parametrize(("change", "place", "words"), [
    (lambda d: d["phases"][1]["plans"].append("fast"), "phases[1].plans[", "unknown plan 'fast'"),
    (lambda d: d["phases"][2].update(levels=[0, 9]), "phases[2].levels[1]", "the task has no level 9"),
    (lambda d: d["operators"].append("op1"), "operators[2]", "operator id 'op1' twice"),
    (lambda d: d["phases"][1].update(plans=[]), "phases[1].plans", "empty phase"),
    (lambda d: d["phases"][2].update(levels=[]), "phases[2].levels", "empty phase"),
    (lambda d: d["plans"].update(auto=["locate", "lift"]), "plans.auto[1]", "unknown subtask 'lift'"),
    (lambda d: d.update(format="vaplan-study/2"), "format", "must be 'vaplan-study/1'"),
    (lambda d: d["phases"].reverse(), "phases[0].name", "needs a data phase before it"),
    (lambda d: d["phases"].insert(0, d["phases"].pop(1)), "phases[1].name", "'training' after 'data'"),
    (lambda d: d["phases"][2].update(order="abba"), "phases[2].order", "must be one of latin, random"),
    (lambda d: d.update(fit="mine"), "fit", "must be one of pooled"),
    (lambda d: d["phases"][1].update(rounds=0), "phases[1].rounds", "must be an integer >= 1"),
])
def test_a_bad_protocol_is_one_line_naming_the_file_and_key(tiny, capsys, change, place, words):
    _edit(tiny, change)
    assert main(["study", "status", str(tiny)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(tiny / "study.yaml") in err and place in err and words in err, err


def _reachable_best(task):
    """The fewest transitions any set of plans leaves unsampled: every subset of the subtasks at once."""
    sw = task.switchable
    every = [c for r in range(len(sw) + 1) for c in itertools.combinations(sw, r)]
    return uncovered_transitions(task, every)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(1, 4))
def test_the_data_plans_sample_every_transition_any_plan_can(seed, n):
    task = vaplan.parse_task(random_task_dict(seed, n_nodes=7, n_subtasks=n), warn=False)
    plans = data_plans(task)
    assert uncovered_transitions(task, plans) == _reachable_best(task)
    assert plans[0] == tuple(task.switchable) and plans[1] == ()
    assert len(set(plans)) == len(plans)


def test_the_data_plans_of_the_disinfection_task_cover_it():
    from importlib import resources

    task = vaplan.load_task(str(resources.files("vaplan") / "examples" / "disinfection.yaml"))
    assert uncovered_transitions(task, data_plans(task)) == set()
