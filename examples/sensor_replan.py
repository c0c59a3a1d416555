"""A sensor change re-plans a running executive (thesis Sec. 7.3.1, Fig. 7.1).

Run:  python examples/sensor_replan.py [STORE.db]   (default: a fresh file in a temp directory)

1. A ROSFuse peripheral ``camera`` reports a clutter reading; ``FeatureExtractor`` turns the
   stream into features (``camera.clutter.mean`` ...).
2. Past trials (synthesised here: the robot's grasp fails more often in clutter) are stored with
   those features in a trial store; ``Predictor.fit`` trains a logistic regression per module and
   reports its held-out Brier score.
3. The simulated executive (``vaplan.sim.SimulatedModules``) runs trials under the ``Adaptive``
   policy (an ``OnlinePlanner`` inside); before each node the latest sensor features go through
   the predictor into the planner. When the camera starts reporting clutter, the plan hands the
   grasp to the operator; when the scene clears, the robot gets it back.
"""

from __future__ import annotations

import os
import random
import sys
import tempfile

import vaplan
from vaplan.analysis.predict import Predictor
from vaplan.data import Event, open_store
from vaplan.rosfuse.features import FeatureExtractor
from vaplan.rosfuse.protocol import FLOAT, Declaration, Message
from vaplan.runtime import Adaptive, Executive
from vaplan.sim import SimulatedModules

TASK = vaplan.loads_task("""
format: vaplan/1
name: sensor-driven pick and place
units: s
start: find
subtasks: {FIND: find the object, GRASP: grasp it, PLACE: place it}
nodes:
  find:  {subtask: FIND,  autonomous: {cost: 1, next: [{to: grasp, p: 0.95}], failure_cost: 5},
                          manual:     {cost: 6, next: [{to: grasp, p: 0.99}], failure_cost: 5}}
  grasp: {subtask: GRASP, autonomous: {cost: 2, next: [{to: place, p: 0.8}], failure_cost: 30},
                          manual:     {cost: 8, next: [{to: place, p: 0.97}], failure_cost: 30}}
  place: {subtask: PLACE, autonomous: {cost: 1, next: [{to: done, p: 0.95}], failure_cost: 5},
                          manual:     {cost: 6, next: [{to: done, p: 0.99}], failure_cost: 5}}
  done:  {goal: true}
""", source="sensor_replan")

CAMERA = Declaration("camera", (FLOAT,), ("clutter",))


def grasp_p(clutter: float) -> float:
    """The (hidden) truth: the robot's grasp success falls with clutter."""
    return 0.97 - 0.8 * clutter


def reading(clutter: float, stamp: float = 0.0) -> Message:
    return Message("camera", (FLOAT,), float_members=(clutter,), stamp=stamp)


def record_history(store, trials: int = 300, seed: int = 1) -> None:
    """Past autonomous grasps with the camera features at the time, into the trial store."""
    rng = random.Random(seed)
    events = []
    for k in range(trials):
        fx = FeatureExtractor([CAMERA], window=5)
        level = rng.random()
        for _ in range(5):
            feats = fx.update(reading(min(1.0, max(0.0, level + rng.gauss(0, 0.05)))))
        ok = rng.random() < grasp_p(level)
        events.append(Event(trial_id=f"hist-{k}", node="grasp", subtask="GRASP", mode="autonomous", start=0.0,
                            end=2.0, result="success" if ok else "fault", next_node="place" if ok else "",
                            features=feats))
    store.add_events(events, task=TASK)


def run(store_path: str, *, trials_per_phase: int = 3, seed: int = 0) -> dict:
    store = open_store(store_path)
    record_history(store)
    predictor = Predictor.fit(store, TASK)
    store.close()
    cal = predictor.calibration["nodes.grasp.autonomous"]

    fx = FeatureExtractor([CAMERA], window=5)
    scene = {"clutter": 0.05}

    def estimator(ex, node):  # the newest sensor reading -> predicted p -> the planner
        features = fx.update(reading(scene["clutter"]))
        return predictor.updates(features)

    policy = Adaptive(estimator=estimator)
    ex = Executive(TASK, policy, modules=SimulatedModules(TASK, seed=seed))
    phases = []
    for label, clutter in (("clear", 0.05), ("cluttered", 0.9), ("clear again", 0.05)):
        scene["clutter"] = clutter
        plans = []
        for _ in range(trials_per_phase):
            res = ex.run_trial()
            plans.append(tuple(policy.plan))
        phases.append({"scene": label, "clutter": clutter, "plan": list(plans[-1]),
                       "p_grasp": predictor.updates(fx.update(reading(clutter)))["nodes.grasp.autonomous.next[0].p"],
                       "last_result": res.result})
    return {"brier": cal.brier, "brier_baseline": cal.brier_baseline, "phases": phases,
            "replans": sum(1 for _, v in policy.proposals if v == "applied")}


def main(argv: list[str]) -> int:
    path = argv[1] if len(argv) > 1 else os.path.join(tempfile.mkdtemp(prefix="vaplan-sensor-"), "trials.db")
    out = run(path)
    print(f"grasp predictor: held-out Brier {out['brier']:.3f} (base rate {out['brier_baseline']:.3f})")
    for ph in out["phases"]:
        print(f"{ph['scene']:<12} clutter {ph['clutter']:.2f}: predicted grasp p {ph['p_grasp']:.2f} -> "
              f"autonomous {{{', '.join(ph['plan'])}}}")
    print(f"re-plans applied: {out['replans']}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
