"""The cell framework (:mod:`vaplan.sim`) with a third cell that is a world, its modules and a judge
(``tests/sim/button_cell``, built on the framework's public names only): the experiment pipeline
runs it end to end, its failures come from its sensor, the runner's results do not depend on the
number of workers, and the live hook hands the manual modules to a session."""

from __future__ import annotations

import math
import threading

import pytest

from support import require_module

require_module("mujoco")
require_module("pyarrow")

from button_cell.button_modules import SENSOR_NOISE, ButtonBatch, ButtonModules, skeleton  # noqa: E402
from button_cell.button_world import CAP_RADIUS  # noqa: E402

import vaplan  # noqa: E402
import vaplan.data  # noqa: E402
from vaplan.runtime import Executive, FixedPlan, MemoryRecorder  # noqa: E402
from vaplan.sim import TrialRunner, events_of, fit_and_validate, open_run, trial_outcomes  # noqa: E402

pytestmark = [pytest.mark.timeout(600)]

DATA = {"auto": ("P1", "P2"), "manual": (), "a1": ("P1",), "a2": ("P2",)}


def _ids(prefix, operators, trials):
    return [(f"{prefix}-op{i + 1}-{k:03d}", f"op{i + 1}", k) for k in range(1, trials + 1) for i in range(operators)]


def _experiment(out, *, workers=1, operators=2, trials=6):
    out, rec = open_run(out)
    store = rec.forward
    sk = skeleton()
    runner = TrialRunner(rec, batch=ButtonBatch(seed=4, operators=operators, max_failures=20), workers=workers,
                         chunk=4)

    def ids(name):
        return _ids(name, operators, trials)

    data = {name: runner.run(name, sk, ("plan", plan), ids(f"data{name}")) for name, plan in DATA.items()}
    v = fit_and_validate(runner, store, sk, events_of(store, "data"), ids)
    summary = v.summary(sk)
    summary["data_trials"] = {name: trial_outcomes(rs) for name, rs in data.items()}
    events = events_of(store, "").to_pylist()
    rec.close()
    store.close()
    return summary, v, events, runner


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _experiment(tmp_path_factory.mktemp("button"))


def test_a_third_cell_runs_the_whole_pipeline(run):
    s, v, events, runner = run
    ladder = vaplan.levels(v.fitted)
    assert s["optimal_level"] == ladder.optimal_level
    assert [r["level"] for r in s["levels"]] == [0, 1, 2]
    for r in s["levels"]:
        assert r["n"] == 12 and r["measured"] > 0
        assert r["predicted"] == pytest.approx(ladder.levels[r["level"]].expected_cost)
    assert all(s["module_n"][f"{p}/{m}"] >= 12 for p in ("P1", "P2") for m in ("autonomous", "manual"))
    assert set(s) >= {"average_error", "autonomous_success", "manual_success", "autonomous_time", "manual_time",
                      "optimum", "ladder"}
    # every trial finished at the goal (a fault goes back to the reach) and the durations are the
    # world's clock: the sum of a trial's executions is its cost
    assert all(d["success"] == d["n"] == 12 for d in s["data_trials"].values())
    assert runner.sim_seconds > 0 and runner.task_seconds >= runner.sim_seconds - 1e-6
    assert {e["mode"] for e in events} >= {"autonomous", "manual"}


def test_the_robots_failures_come_from_its_sensor(run):
    """The autonomous reach goes where a range reading with noise SENSOR_NOISE puts the button and the
    judge wants the finger over the cap: P(success) = P(|N(0, sd)| <= radius) (the servo's 1 mm
    tolerance aside); the fitted probability is within four binomial standard errors of it."""
    s, v, _events, _runner = run
    p = math.erf(CAP_RADIUS / SENSOR_NOISE / math.sqrt(2))
    n = s["module_n"]["P1/autonomous"]
    got = s["autonomous_success"]["P1"]
    assert abs(got - p) <= 4 * math.sqrt(p * (1 - p) / n), (got, p, n)
    assert s["autonomous_success"]["P2"] == 1.0  # pressing straight down never misses


def test_the_results_do_not_depend_on_the_workers(tmp_path):
    sk = skeleton()
    got = []
    for workers in (1, 2):
        out, rec = open_run(tmp_path / f"w{workers}")
        runner = TrialRunner(rec, batch=ButtonBatch(seed=9, operators=2), workers=workers, chunk=2)
        res = runner.run("data", sk, ("plan", ("P1",)), _ids("x", 2, 4))
        rows = [(e["trial_id"], e["node"], e["mode"], e["result"], round(e["end"] - e["start"], 9))
                for e in events_of(rec.forward, "x").to_pylist()]
        rec.close()
        rec.forward.close()
        got.append((res, rows))
    assert got[0] == got[1]
    assert [r["trial_id"] for r in got[0][0]] == [t[0] for t in _ids("x", 2, 4)]  # in trial order


class _Lock:
    """A re-entrant lock that says how deep this thread holds it."""

    def __init__(self):
        self.inner = threading.RLock()
        self.depth = 0

    def __enter__(self):
        self.inner.acquire()
        self.depth += 1

    def __exit__(self, *exc):
        self.depth -= 1
        self.inner.release()


class _Person:
    """A scripted live session: puts the finger over the button (P1) or presses it (P2)."""

    def __init__(self):
        self.lock = _Lock()
        self.attached, self.performed, self.cleared = [], [], 0

    def attach(self, state, *, subtask, autonomous):
        assert self.lock.depth > 0  # the world is shown under the lock
        self.attached.append((subtask, autonomous))

    def perform(self, state, subtask, *, timeout=None):
        assert self.lock.depth == 0  # the person's work never holds the HUD out
        self.performed.append(subtask)
        w = state.cell
        with self.lock:
            if subtask == "P1":
                w.set[0] = w.button_x
                w.advance(20)
            else:
                w.command(0.0, -0.1)
                while w.deepest < 0.006:
                    w.advance()
                w.hold()
        return "ok", 2.0

    def clear_cancel(self):
        self.cleared += 1


def test_the_live_hook_hands_manual_modules_to_the_session():
    person = _Person()
    seen = []

    class Watched(ButtonModules):
        def autonomous_module(self, st, ctx, rng):
            seen.append(person.lock.depth)  # a robot module runs holding the session's lock
            return super().autonomous_module(st, ctx, rng)

    mods = Watched(seed=1, live=person, scenes=lambda tid: 0.05)
    rec = MemoryRecorder()
    ex = Executive(skeleton(), FixedPlan(("P2",)), modules=mods, recorder=rec)
    r = ex.run_trial(trial_id="live-1")
    mods.close()
    assert r.result == "success"
    assert person.cleared == 1 and person.performed == ["P1"] and seen == [1]
    assert person.attached == [("P1", False), ("P2", True)]
    manual = next(e for e in rec.events if e["mode"] == "manual")
    assert manual["end"] - manual["start"] >= 2.0  # the session's seconds count
