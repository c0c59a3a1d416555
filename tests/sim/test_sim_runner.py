"""Simulated modules/operators and Monte Carlo trials through the executive; `vaplan simulate`."""

from __future__ import annotations

import json
import math
import os
import pathlib
import re

import numpy as np
import pytest

import vaplan
from vaplan.cli import main
from vaplan.errors import PlanError
from vaplan.runtime import Executive, FailureHandling, FixedPlan, MemoryRecorder, SQLiteRecorder
from vaplan.sim import (
    PolicySpec,
    SimulatedModules,
    SimulatedOperator,
    duration_sampler,
    make_operators,
    simulate,
)

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"
NAMES = ["disinfection", "disinfection_low_performer", "bin_picking_uncluttered", "bin_picking_cluttered",
         "pick_and_place_vap"]
N_UNIT = int(os.environ.get("VAPLAN_SIM_TRIALS", "1500"))


@pytest.mark.parametrize("name", NAMES)
def test_mean_trial_cost_converges_to_expected_cost(name):
    """Every level of every bundled example: |measured - E(start)| <= 4.5 standard errors.

    Trials run until they finish (no attempt caps: a plan with finite E ends with probability 1);
    plans whose time to finish is long (many restarts per trial) get fewer trials, so the check
    stays a few seconds per example."""
    task = vaplan.load_task(EXAMPLES / f"{name}.yaml")
    ladder = vaplan.levels(task)
    uncapped = FailureHandling(max_failures=None, max_visits=None)
    for lv in ladder.levels:
        n = N_UNIT if lv.expected_cost < 300 else max(150, N_UNIT // 10)
        r = simulate(task, PolicySpec("level", lv.level), trials=n, seed=100 + lv.level, workers=1,
                     failure=uncapped)
        assert r.predicted == pytest.approx(lv.expected_cost)
        assert r.plan == lv.autonomous and r.level == lv.level
        assert r.aborted == 0 and r.measured is not None
        assert abs(r.mean_cost - r.predicted) <= 4.5 * r.stderr, (name, lv.level, r.mean_cost, r.predicted)


def test_convergence_detects_a_wrong_model():
    """The check can fail: a world whose autonomous P1 is worse than the plan assumes is caught."""
    task = vaplan.load_task(EXAMPLES / "pick_and_place_vap.yaml")
    lv = vaplan.levels(task).levels[-1]
    path = next(p for p, _ in task.parameters() if p.endswith(".autonomous.next[0].p"))
    world = task.with_values({path: task.get(path) * 0.6})
    ex = Executive(task, FixedPlan(lv.autonomous), modules=SimulatedModules(world, seed=3))
    costs = [ex.run_trial().cost for _ in range(3000)]
    mean, se = np.mean(costs), np.std(costs, ddof=1) / math.sqrt(len(costs))
    assert abs(mean - lv.expected_cost) > 4.5 * se


def test_results_do_not_depend_on_worker_count(tmp_path):
    task = vaplan.load_task(EXAMPLES / "bin_picking_uncluttered.yaml")
    a = simulate(task, PolicySpec("optimal"), trials=700, seed=5, workers=1, chunk=200)
    b = simulate(task, PolicySpec("optimal"), trials=700, seed=5, workers=2, chunk=200)
    assert a.costs == b.costs and a.n_events == b.n_events
    c = simulate(task, PolicySpec("optimal"), trials=700, seed=6, workers=1, chunk=200)
    assert c.costs != a.costs


@pytest.mark.parametrize("kind", ["gamma", "exponential", "lognormal"])
def test_duration_distributions_have_unit_mean(kind):
    draw = duration_sampler(kind, 0.4, np.random.default_rng(0))
    xs = np.array([draw() for _ in range(40000)])
    assert abs(xs.mean() - 1.0) < 4.5 * xs.std() / math.sqrt(len(xs))
    if kind != "exponential":
        assert xs.std() == pytest.approx(0.4, rel=0.05)
    assert duration_sampler("fixed", 0.4, np.random.default_rng(0)) is None
    with pytest.raises(PlanError, match="unknown duration"):
        duration_sampler("uniform", 0.3, np.random.default_rng(0))
    with pytest.raises(PlanError, match="cv must be"):
        duration_sampler("gamma", 0.0, np.random.default_rng(0))


def test_operators_learn_over_trial_index():
    op = SimulatedOperator("ana", time_factor0=2.0, fault_factor0=3.0, learning_rate=0.7)
    assert op.time_factor(1) == 2.0 and op.fault_factor(1) == 3.0
    assert op.time_factor(10) < op.time_factor(2) < op.time_factor(1)
    assert op.time_factor(200) == pytest.approx(1.0)
    ops = make_operators(4, seed=1)
    assert [o.name for o in ops] == ["op1", "op2", "op3", "op4"] and ops == make_operators(4, seed=1)
    # measured manual times and fault rates improve from the first to the third trial (Tables 6.1 -> 6.2)
    task = vaplan.load_task(EXAMPLES / "bin_picking_uncluttered.yaml")
    rec = MemoryRecorder()
    simulate(task, PolicySpec("level", 0), trials=3 * 600, operators=3, seed=2, workers=1, recorder=rec)
    manual = [e for e in rec.events if e["mode"] == "manual"]

    def stats(t):
        es = [e for e in manual if e["trial_index"] == t]
        return np.mean([e["end"] - e["start"] for e in es]), np.mean([e["result"] == "fault" for e in es])

    (d1, f1), (d3, f3) = stats(1), stats(3)
    assert d3 < d1 and f3 < f1
    assert {e["operator"] for e in manual} == {"op1", "op2", "op3"}


def test_every_trial_records_level_and_plan(tmp_path):
    task = vaplan.load_task(EXAMPLES / "disinfection.yaml")
    db = tmp_path / "s.db"
    rec = SQLiteRecorder(db, durability="trial")
    r = simulate(task, PolicySpec("level", 2), trials=300, seed=1, recorder=rec, chunk=100)
    trials = rec.trials()
    assert len(trials) == 300 and all(t["status"] == "finished" for t in trials)
    assert {(t["level"], t["plan"]) for t in trials} == {(2, ",".join(r.plan))}
    assert sum(t["n_events"] for t in trials) == r.n_events == len(rec.events())
    assert sum(t["cost"] for t in trials) / 300 == pytest.approx(r.mean_cost)
    rec.close()


def test_cli_simulate_json_and_store(tmp_path, capsys):
    db = tmp_path / "trials.db"
    f = str(EXAMPLES / "bin_picking_cluttered.yaml")
    code = main(["simulate", f, "--level", "2", "--trials", "400", "--store", str(db), "--json", "--workers", "1"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["level"] == 2 and out["trials"] == 400 and abs(out["z"]) <= 4.5
    assert out["predicted"] == pytest.approx(vaplan.levels(vaplan.load_task(f)).levels[2].expected_cost)
    code = main(["simulate", f, "--optimal", "--trials", "50", "--operators", "2", "--store", str(db)])
    cap = capsys.readouterr()
    text = cap.out
    assert code == 0 and "predicted E(start)" in text and "measured mean trial cost" in text
    run_id = re.search(r"\(run ([^)]+)\) written to ", cap.err).group(1)
    with SQLiteRecorder(db) as rec:
        assert len(rec.trials()) == 450
        assert {e["operator"] for e in rec.events() if e["trial_id"].startswith("sim-" + run_id[:10])} \
            == {"op1", "op2"}
    from vaplan.data import open_store

    store = open_store(str(db))
    assert store.count() == sum(1 for _ in SQLiteRecorder(db).events())
    store.close()


@pytest.mark.parametrize("argv, msg", [
    (["--level", "99"], "--level: level must be an integer in [0, 5], got 99"),
    (["--vap", "1"], "nodes."),  # VAP needs a chain
    (["--plan", "P1,Q9"], "--plan: unknown subtask 'Q9'"),
])
def test_cli_simulate_bad_input_is_one_line(tmp_path, capsys, argv, msg):
    f = str(EXAMPLES / "bin_picking_cluttered.yaml")
    code = main(["simulate", f, *argv, "--trials", "5", "--store", str(tmp_path / "x.db")])
    err = capsys.readouterr().err
    assert code == 2 and msg in err and len(err.strip().splitlines()) == 1


def test_cli_simulate_argument_errors(tmp_path, capsys):
    f = str(EXAMPLES / "bin_picking_cluttered.yaml")
    with pytest.raises(SystemExit) as e:
        main(["simulate", f, "--level", "1", "--trials", "0", "--store", str(tmp_path / "x.db")])
    assert e.value.code == 2 and "positive integer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["simulate", f, "--trials", "3", "--store", str(tmp_path / "x.db")])
    assert "one of the arguments" in capsys.readouterr().err
    code = main(["simulate", str(tmp_path / "missing.yaml"), "--optimal", "--trials", "3", "--store",
                 str(tmp_path / "x.db")])
    assert code == 2 and "missing.yaml" in capsys.readouterr().err


@pytest.mark.parametrize("kw, error", [
    ({"trials": 0}, "trials must be an integer >= 1, got 0"),
    ({"trials": True}, "trials must be an integer >= 1, got True"),
    ({"operators": -1}, "operators must be an integer >= 0, got -1"),
    ({"operators": 1.5}, "operators must be an integer >= 0, got 1.5"),
    ({"chunk": 0}, "chunk must be an integer >= 1, got 0"),
    ({"workers": 0}, "workers must be an integer >= 1 or None, got 0"),
])
def test_simulate_arguments_are_checked(kw, error):
    task = vaplan.load_task(EXAMPLES / "pick_and_place_vap.yaml")
    with pytest.raises(PlanError) as err:
        simulate(task, PolicySpec("level", 0), **{"trials": 2, **kw})
    assert str(err.value) == error
    assert simulate(task, PolicySpec("level", 0), trials=3.0, workers=1).trials == 3  # a JSON number
