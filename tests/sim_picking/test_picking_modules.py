"""P1-P5 as executive modules in the simulated cell: autonomous and simulated-operator modules on easy
scenes, measured success rates, durations from the simulator clock, soft errors as retries."""

from __future__ import annotations

from collections import Counter, defaultdict

from support import require_module

require_module("mujoco")
require_module("cv2")

from vaplan.runtime import Executive, FailureHandling, FixedPlan, MemoryRecorder  # noqa: E402
from vaplan.sim import OperatorModel  # noqa: E402
from vaplan.sim.picking import make_cell_operators, skeleton  # noqa: E402
from vaplan.sim.picking.pick_modules import CellModules  # noqa: E402
from vaplan.sim.picking.pick_world import generate_cell_scene  # noqa: E402

EASY = {}


def _easy(trial_id):
    # easy scenes: four separated targets, no clutter
    k = int(trial_id.rsplit("-", 1)[1])
    return generate_cell_scene("uncluttered", seed=1000 + k, n_clutter=0)


def _run(plan, n, *, operators=None, scenes=_easy):
    ops = {o.name: o for o in (operators or make_cell_operators(2, seed=3))}
    mods = CellModules("uncluttered", seed=5, operators=ops, scenes=scenes)
    rec = MemoryRecorder()
    # module behaviour, not time to finish: a trial restarts (failure_to) at most twice here
    ex = Executive(skeleton(), FixedPlan(plan), modules=mods, recorder=rec, failure=FailureHandling(max_failures=2))
    names = sorted(ops)
    res = [ex.run_trial(trial_id=f"t-{k}", operator_id=names[k % len(names)], trial_index=k // len(names) + 1)
           for k in range(n)]
    mods.close()
    return res, rec.events, mods


def _rates(events):
    per = defaultdict(Counter)
    for e in events:
        if e["subtask"] and e["end"] - e["start"] > 0:
            per[(e["subtask"], e["mode"])][e["result"]] += 1
    return {k: v["success"] / (v["success"] + v["fault"]) for k, v in per.items() if v["success"] + v["fault"]}


def test_autonomous_modules_succeed_on_easy_scenes():
    res, events, mods = _run(("P1", "P2", "P3", "P4", "P5"), 8)
    rates = _rates(events)
    assert {s for s, m in rates} == {"P1", "P2", "P3", "P4", "P5"}
    for (s, m), r in rates.items():
        assert m == "autonomous"
        assert r >= 0.6, (s, r, rates)
    assert sum(r.result == "success" for r in res) >= 4
    # durations come from the simulator clock, and perception ran (camera frames rendered)
    assert all(e["end"] >= e["start"] for e in events)
    assert mods.frames >= 8 * 4
    assert mods.sim_seconds > 8 * 3.0


def test_manual_modules_operators_are_slower_and_succeed():
    res, events, _ = _run((), 6)
    rates = _rates(events)
    assert {s for s, m in rates} == {"P1", "P2", "P4", "P5"}  # manual P3 only precedes an autonomous P1
    assert all(m == "manual" for s, m in rates)
    assert sum(r.result == "success" for r in res) >= 3
    _, auto_events, _ = _run(("P1", "P2", "P3", "P4", "P5"), 3)
    t_man = sum(e["end"] - e["start"] for e in events if e["subtask"]) / len(res)
    t_auto = sum(e["end"] - e["start"] for e in auto_events if e["subtask"]) / 3
    assert t_man > t_auto


def test_operator_selects_then_robot_positions():
    res, events, _ = _run(("P1",), 4)
    modes = {(e["subtask"], e["mode"]) for e in events if e["subtask"] and e["end"] > e["start"]}
    assert ("P3", "manual") in modes and ("P1", "autonomous") in modes


def test_sloppy_operator_re_attempts_and_learns():
    sloppy = OperatorModel("op1", px_noise=6.0, tolerance_px=2.0, recheck=1.2, novice=2.5, learning_rate=1.0)
    assert sloppy.at_trial(1).px_noise > sloppy.at_trial(5).px_noise > sloppy.px_noise * 0.99
    res, events, _ = _run((), 4, operators=[sloppy])
    assert any(e["result"] == "retry" for e in events)


def test_trials_are_reproducible():
    a = [r.cost for r in _run(("P1", "P2", "P3", "P4", "P5"), 2)[0]]
    b = [r.cost for r in _run(("P1", "P2", "P3", "P4", "P5"), 2)[0]]
    assert a == b
