"""What a trial of the cell costs: the module durations cover the trial's simulated clock (nothing
happens between modules, the return home included), and a manual module's time does not depend on
whether the module before it was autonomous or manual."""

from __future__ import annotations

from support import require_module

require_module("mujoco")
require_module("cv2")

from vaplan.runtime import Executive, FailureHandling, FixedPlan, MemoryRecorder  # noqa: E402
from vaplan.sim import OperatorModel  # noqa: E402
from vaplan.sim.picking import make_cell_operators, skeleton  # noqa: E402
from vaplan.sim.picking.pick_experiment import _order_variant  # noqa: E402
from vaplan.sim.picking.pick_modules import CellModules  # noqa: E402
from vaplan.sim.picking.pick_world import CLEAN  # noqa: E402


def _trials(task, plan, ids, *, operators, failure, seed=2, **options):
    mods = CellModules("uncluttered", seed=seed, operators={o.name: o for o in operators}, **options)
    rec = MemoryRecorder()
    ex = Executive(task, FixedPlan(plan), modules=mods, recorder=rec, failure=failure)
    names = [o.name for o in operators]
    res = [ex.run_trial(trial_id=t, operator_id=names[k % len(names)], trial_index=1) for k, t in enumerate(ids)]
    mods.close()
    return res, rec.events


def test_durations_cover_the_trial_clock_restarts_included():
    # a sloppy operator whose first re-attempt is a hard fault: the trial goes home and starts again
    sloppy = OperatorModel("op1", px_noise=6.0, tolerance_px=2.0, recheck=1.2)
    res, events = _trials(skeleton(), (), ["a-1"], operators=[sloppy],
                          failure=FailureHandling(max_retries=0, max_failures=1))
    homes = 0
    for r in res:
        rows = [e for e in events if e["trial_id"] == r.trial_id]
        assert abs(r.cost - sum(e["end"] - e["start"] for e in rows)) < 1e-6
        clock = 0.0
        for e in rows:
            f = e["features"] or {}
            if "clock" not in f:
                assert e["end"] == e["start"], e  # only the zero-time fixed steps and dispatches
                continue
            a, b = f["clock"]
            assert abs(a - clock) < 1e-3, (r.trial_id, e["node"], a, clock)  # no time between modules
            assert abs((e["end"] - e["start"]) - (b - a + f["processing"])) < 1e-3
            clock = b
            homes += e["node"] == "home"
    assert homes >= 1


def test_a_manual_module_takes_as_long_after_an_autonomous_one():
    # the same scenes and noise seeds; only the mode of P4 before the manual P2 differs. The clean
    # world, any item a success: what is tested is the time accounting, not the world's difficulty
    ops = make_cell_operators(2, seed=0)
    task = _order_variant(skeleton(), "height_first")
    ids = [f"p-{k}" for k in range(6)]
    fh = FailureHandling(max_retries=3, max_failures=0)

    def roll_times(plan):
        _, events = _trials(task, plan, ids, operators=ops, failure=fh, seed=0, realism=CLEAN, specified=False)
        out = dict.fromkeys(ids, 0.0)
        for e in events:
            if e["node"] == "roll_second" and e["mode"] == "manual":
                out[e["trial_id"]] += e["end"] - e["start"]
        return out

    after_manual, after_auto = roll_times(()), roll_times(("P4",))
    reached = [t for t in ids if after_manual[t] and after_auto[t]]  # a trial may fault before P2
    assert len(reached) >= 2, (after_manual, after_auto)
    same = sum(abs(after_manual[t] - after_auto[t]) < 0.05 for t in reached)
    assert same >= max(2, len(reached) - 1), (after_manual, after_auto)
