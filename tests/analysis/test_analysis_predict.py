"""Probability predictors: recover a known feature -> p relation, calibration, planner wiring, demo."""

from __future__ import annotations

import importlib.util
import math
import pathlib
import random

import pytest

import vaplan
from vaplan.analysis import OnlinePlanner
from vaplan.analysis.predict import Predictor, reliability_plot
from vaplan.data import Event, open_store
from vaplan.errors import InputError

ROOT = pathlib.Path(__file__).resolve().parents[2]

TASK = vaplan.loads_task("""
format: vaplan/1
name: two-way
units: s
start: a
subtasks: {PA: a, PB: b}
nodes:
  a: {subtask: PA, autonomous: {cost: 1, next: [{to: b, p: 0.5}, {to: G, p: 0.3}], failure_cost: 9},
                   manual: {cost: 5, next: [{to: b, p: 0.9}], failure_cost: 9}}
  b: {subtask: PB, autonomous: {cost: 1, next: [{to: G, p: 0.8}], failure_cost: 4},
                   manual: {cost: 3, next: [{to: G, p: 0.95}], failure_cost: 4}}
  G: {goal: true}
""", source="two-way")


def _truth(x: float) -> float:
    return 1 / (1 + math.exp(-(0.5 + 2.5 * x)))


def _events(n=1500, seed=0):
    rng = random.Random(seed)
    ev = []
    for k in range(n):
        x = rng.uniform(-2, 2)
        ok = rng.random() < _truth(x)
        ev.append(Event(trial_id=f"t{k}", node="b", subtask="PB", mode="autonomous", start=0, end=1,
                        result="success" if ok else "fault", next_node="G" if ok else "",
                        features={"x": x, "noise": rng.random()}))
        # module a: three classes (b, G, fault) driven by x
        u = rng.random()
        pb, pg = 0.6 * _truth(x), 0.3
        to = "b" if u < pb else ("G" if u < pb + pg else "")
        ev.append(Event(trial_id=f"t{k}", node="a", subtask="PA", mode="autonomous", start=0, end=1,
                        result="success" if to else "fault", next_node=to, features={"x": x}))
    return ev


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    s = open_store(tmp_path_factory.mktemp("pred") / "t.db")
    s.add_events(_events(), task=TASK)
    yield s
    s.close()


def test_predictor_recovers_the_relation_and_is_calibrated(store, tmp_path):
    pred = Predictor.fit(store, TASK)
    for x in (-1.5, 0.0, 1.0):
        p = pred.updates({"x": x, "noise": 0.5})["nodes.b.autonomous.next[0].p"]
        assert abs(p - _truth(x)) < 0.06, (x, p)
    cal = pred.calibration["nodes.b.autonomous"]
    assert cal.n_test == round(0.25 * 1500) and cal.n_train + cal.n_test == 1500
    assert cal.brier < cal.brier_baseline - 0.03  # features help
    assert sum(b[2] for b in cal.bins) == cal.n_test
    assert all(abs(pm - obs) < 0.15 for pm, obs, c in cal.bins if c >= 40)
    png = reliability_plot(pred, tmp_path / "rel.png")
    assert pathlib.Path(png).read_bytes()[:4] == b"\x89PNG"
    # three classes on module a: each outcome gets its class, the group stays <= 1
    u = pred.updates({"x": 1.0})
    pa, pg = u["nodes.a.autonomous.next[0].p"], u["nodes.a.autonomous.next[1].p"]
    assert abs(pa - 0.6 * _truth(1.0)) < 0.08 and abs(pg - 0.3) < 0.06 and pa + pg <= 1


def test_updates_drive_the_online_planner(store):
    pred = Predictor.fit(store, TASK)
    planner = OnlinePlanner(TASK)
    seen = set()
    expected = TASK
    for x in (-2.0, 0.0, 2.0, -2.0):
        vals = pred.updates({"x": x})  # ordered so that applying them one by one stays valid
        planner.update(vals)
        expected = expected.with_values(vals)
        assert planner.levels() == vaplan.levels(expected)
        assert planner.optimum() == vaplan.optimum(expected)
        seen.add(planner.optimum().autonomous)
    assert len(seen) > 1  # the sensor changes the plan


def test_any_estimator_with_predict_proba_and_errors(store):
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.svm import LinearSVC

    pred = Predictor.fit(store, TASK, estimator=RandomForestClassifier(n_estimators=30, random_state=0),
                         modules=[("b", "autonomous")])
    assert set(pred.calibration) == {"nodes.b.autonomous"}
    assert 0 < pred.updates({"x": 0.0})["nodes.b.autonomous.next[0].p"] <= 1
    with pytest.raises(InputError, match="predict_proba"):
        Predictor.fit(store, TASK, estimator=LinearSVC())
    with pytest.raises(InputError, match="no module"):
        Predictor.fit(store, TASK, modules=[("a", "manual")])


def test_sensor_replan_demo(tmp_path):
    spec = importlib.util.spec_from_file_location("sensor_replan", ROOT / "examples" / "sensor_replan.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.run(str(tmp_path / "trials.db"), trials_per_phase=2)
    clear, cluttered, again = out["phases"]
    assert "GRASP" in clear["plan"] and "GRASP" not in cluttered["plan"] and "GRASP" in again["plan"]
    assert cluttered["p_grasp"] < 0.5 < clear["p_grasp"]
    assert out["replans"] >= 2 and out["brier"] < out["brier_baseline"]
