"""Three toy modules wired into the vaplan executive, run under each policy, records shown.

Run:  python examples/runtime_toy.py [STORE.db]     (default: a fresh file in a temp directory)

The task is a three-step pick-and-place chain (find -> grasp -> place). The "robot" modules are
plain and async Python functions that succeed or fail at random; the "operator" is scripted here
(use ``TerminalOperator()`` to be prompted instead). See docs/runtime.md.
"""

from __future__ import annotations

import asyncio
import os
import random
import sys
import tempfile

import vaplan
from vaplan.runtime import (
    Adaptive,
    Executive,
    FailureHandling,
    Fault,
    FixedPlan,
    RecordingRobot,
    ScriptedOperator,
    Success,
    VapPlus,
    VapThreshold,
    open_recorder,
)

TASK = vaplan.loads_task("""
format: vaplan/1
name: toy pick and place
units: s
start: find
subtasks: {FIND: find the object, GRASP: grasp it, PLACE: place it}
nodes:
  find:  {subtask: FIND,  autonomous: {cost: 0.02, next: [{to: grasp, p: 0.9}], failure_cost: 1},
                          manual:     {cost: 0.5, next: [{to: grasp, p: 0.99}], failure_cost: 1}}
  grasp: {subtask: GRASP, autonomous: {cost: 0.03, next: [{to: place, p: 0.7}], failure_cost: 1},
                          manual:     {cost: 0.2, next: [{to: place, p: 0.95}], failure_cost: 1}}
  place: {subtask: PLACE, autonomous: {cost: 0.01, next: [{to: done, p: 0.95}], failure_cost: 1},
                          manual:     {cost: 0.5, next: [{to: done, p: 0.99}], failure_cost: 1}}
  done:  {goal: true}
""", source="toy")

rng = random.Random(7)


# -- three toy robot modules: a plain function, one that records a sensor feature, an async one --
def find(ctx):
    """Pretend to look for the object (a plain callable)."""
    return "grasp" if rng.random() < 0.9 else Fault("object not found")


def grasp(ctx):
    """Grasping: fills ``ctx.features`` with a (fake) sensor reading the store keeps."""
    ctx.features["clutter"] = round(rng.random(), 2)
    return Success("place") if rng.random() < 0.7 else Fault("grasp slipped")


async def place(ctx):
    """Placing, as an ``async`` module (e.g. awaiting a ROS action)."""
    await asyncio.sleep(0.01)
    return "done" if rng.random() < 0.95 else Fault("dropped")


def human(ctx):
    """The manual module: asks the operator interface (scripted here, a terminal in real use)."""
    return ctx.operator.perform(ctx)


def build(policy, operator, recorder, **kw):
    ex = Executive(TASK, policy, operator=operator, robot=RecordingRobot(), recorder=recorder, **kw)
    ex.register("FIND", autonomous=find, manual=human)
    ex.register("GRASP", autonomous=grasp, manual=human)
    ex.register("PLACE", autonomous=place, manual=human, timeout=2.0)
    return ex


def main(store: str) -> None:
    rec = open_recorder(store)
    runs = [
        ("fixed plan {FIND, PLACE}", FixedPlan(["FIND", "PLACE"]), ScriptedOperator()),
        # Alg. 2.1: the operator lowers A_L from 3 to 1 before the grasp
        ("VAP, A_L set between subtasks", VapThreshold(3), ScriptedOperator(levels=[None, 1, None])),
        ("VAP+ optimal level", VapPlus("optimal"), ScriptedOperator()),
        # before the grasp a (pretend) clutter sensor says the object is isolated: GRASP's autonomous
        # p rises, the planner proposes running GRASP autonomously, the operator approves
        ("adaptive, mixed initiative",
         Adaptive(mixed_initiative=True, proposal_timeout=5.0,
                  estimator=lambda ex, node: {"nodes.grasp.autonomous.next[0].p": 0.98} if node == "grasp" else None),
         ScriptedOperator(answers=[True])),
    ]
    for title, policy, op in runs:
        ex = build(policy, op, rec, failure=FailureHandling(on_fault="operator", max_attempts=1))
        r = ex.run_trial(operator_id="ana", condition="demo", trial_index=1)
        ex.close()
        print(f"{title:32s} -> {r.result:8s} cost {r.cost:.3f} s, level {r.level}, plan {','.join(r.plan) or '-'}")
    print()
    print("trials in the store:")
    for t in rec.trials():
        print(f"  {t['trial_id'][:16]:16s} {t['policy']:9s} level={t['level']!s:5s} plan={t['plan']:18s} "
              f"{t['status']:9s} {t['result']:8s} events={t['n_events']}")
    print("events of the last trial (trial-data schema + runtime columns):")
    last = rec.trials()[-1]["trial_id"]
    for e in rec.events(last):
        print(f"  {e['node']:6s} {e['mode']:10s} {e['result']:7s} -> {e['next_node'] or '-':6s} "
              f"{e['end'] - e['start']:.3f} s  level={e['level']} plan={e['plan']} features={e['features']} "
              f"reason={e['reason']}")
    print("runtime log:", [(g["kind"], g["payload"].get("verdict")) for g in rec.logs()])
    rec.close()
    print(f"\nstore: {store}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(tempfile.mkdtemp(), "toy_trials.db"))
