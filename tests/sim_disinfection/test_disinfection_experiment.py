"""`vaplan experiment disinfection` end to end at a tiny size, its summary keys and its bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest  # noqa: E402

from support import require_module  # noqa: E402
from support.counting import check_thesis_counting  # noqa: E402

require_module("mujoco", hint="pip install 'vaplan[sim]'")
require_module("pyarrow")

import vaplan  # noqa: E402
import vaplan.data  # noqa: E402
from vaplan.sim.disinfection import skeleton  # noqa: E402
from vaplan.sim.disinfection.door_experiment import DATA_PLANS, RunningFit, run_experiment  # noqa: E402

PICKING_KEYS = {"optimal_level", "levels", "average_error", "autonomous_success", "manual_success",
                "autonomous_time", "manual_time", "module_n", "optimum", "faults", "timing"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dis")
    res = run_experiment(operators=1, trials=1, out=out, seed=5, workers=1, low_performer=False, scenes="easy",
                         max_failures=1)
    return res, out


def test_summary_has_the_picking_keys_and_the_chapter_5_ones(run):
    res, out = run
    s = json.loads((out / "summary.json").read_text())
    assert set(s) >= PICKING_KEYS | {"coverage", "table_5_5", "table_5_6", "low_performer", "thesis_counting"}
    check_thesis_counting(s)
    # one data round: its cumulative fit under each rule is the main fit under that rule
    assert [e["round"] for e in s["learning"]] == [1]
    for key in ("autonomous_success", "manual_success", "module_n"):
        assert s["learning"][0]["cumulative"][key] == s[key]
        assert s["learning"][0]["thesis_counting"]["this_round"][key] == s["thesis_counting"][key]
    assert s["learning_stable_from"] == {"this_round": 1, "cumulative": 1,
                                         "thesis_counting": {"this_round": 1, "cumulative": 1}}
    report = (out / "report.html").read_text()
    assert report.startswith("<!doctype html>") and report.count("<h3>Fitted from") == 4
    fitted = vaplan.load_task(out / "fitted.yaml")
    ladder = vaplan.levels(fitted)
    assert s["optimal_level"] == ladder.optimal_level
    assert [r["level"] for r in s["levels"]] == list(range(len(ladder.levels)))
    for r in s["levels"]:
        assert set(r) >= {"level", "predicted", "measured", "n", "stderr", "autonomous"}
        assert r["n"] == 1 and r["measured"] > 0
        assert r["predicted"] == pytest.approx(ladder.levels[r["level"]].expected_cost)
        assert r["autonomous"] == list(ladder.levels[r["level"]].autonomous)
    errs = [(r["measured"] - r["predicted"]) / r["measured"] for r in s["levels"]]
    assert s["average_error"] == pytest.approx(sum(errs) / len(errs))
    assert s["optimum"]["expected_cost"] == pytest.approx(vaplan.optimum(fitted).expected_cost)
    assert len(s["table_5_5"]["rows"]) == len(skeleton().switchable)
    assert s["table_5_6"]["verdict"] in ("monotone", "holds", "fails")
    cov = s["coverage"]
    assert cov["mean"] is None or 0 <= cov["mean"] <= 1
    assert set(cov["per_level"]) == {str(r["level"]) for r in s["levels"]}
    t = s["timing"]
    assert t["task_seconds"] > 0 and t["worker_seconds"] > 0
    assert t["real_time_factor"] == pytest.approx(t["task_seconds"] / t["worker_seconds"])


def test_every_module_is_sampled_and_the_store_holds_every_trial(run):
    res, out = run
    s = res.summary
    # phase 1's plans reach every autonomous module, and the mixed plan the manual P1 (the only
    # path to it); with a cap of one failure transition the manual modules after an abort may not
    # be reached, so only the first ones of the manual plan are required
    n = s["module_n"]
    assert set(n) == {f"{k}/{m}" for k in skeleton().switchable for m in ("autonomous", "manual")}
    assert all(n[f"{k}/autonomous"] > 0 for k in skeleton().switchable), n
    assert n["P1/manual"] > 0 and n["P2/manual"] > 0, n
    store = vaplan.data.open_store(str(out / "trials.db"))
    ids = set(store.events().column("trial_id").to_pylist())
    store.close()
    assert len(ids) == len(DATA_PLANS) + len(s["levels"])


def test_running_fit_follows_a_module_that_got_worse():
    task = skeleton()
    fit = RunningFit(task, prior=4.0, forget=0.8)
    first = fit.estimate()
    assert first["nodes.kinematics.autonomous.next[0].p"] == pytest.approx(0.5)
    assert fit.estimate() == {}  # nothing moved: nothing re-sent
    for _ in range(10):
        fit.observe({"node": "kinematics", "mode": "autonomous", "result": "fault", "start": 0.0, "end": 7.0})
    got = fit.estimate()
    p = got["nodes.kinematics.autonomous.next[0].p"]
    w = 4.0 * 0.8**10 + sum(0.8**k for k in range(10))
    assert p == pytest.approx(max(4.0 * 0.8**10 * 0.5 / w, 0.02), abs=1e-4)
    assert got["nodes.kinematics.autonomous.cost"] == pytest.approx(
        (4.0 * 0.8**10 * 1.0 + 7.0 * sum(0.8**k for k in range(10))) / w, abs=1e-4)
    assert not math.isnan(p)


def _cli(*argv, tmp_path):
    return subprocess.run([sys.executable, "-m", "vaplan", "experiment", "disinfection", *argv, "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("argv, place", [
    (["--operators", "0", "--trials", "1"], "--operators"),
    (["--operators", "1", "--trials", "0"], "--trials"),
    (["--operators", "1", "--trials", "1", "--workers", "0"], "--workers"),
    (["--operators", "1", "--trials", "1", "--perturb", "nosuch"], "--perturb"),
    (["--operators", "1", "--trials", "1", "--perturb", "S"], "--perturb"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, argv, place):
    p = _cli(*argv, tmp_path=tmp_path)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and place in lines[0] and "Traceback" not in p.stderr


def test_unknown_operator_set_rejected_by_the_parser(tmp_path):
    p = _cli("--operators", "1", "--trials", "1", "--operator-set", "expert", tmp_path=tmp_path)
    assert p.returncode == 2 and "expert" in p.stderr and "Traceback" not in p.stderr


def test_out_that_is_a_file_is_one_line_exit_2(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    p = _cli("--operators", "1", "--trials", "1", tmp_path=f)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--out" in p.stderr


def test_perturbed_provider_still_recovers():
    """Under --perturb the executive must still run the cell's recovery (a reset drives back)."""
    from vaplan.sim.disinfection.door_modules import DoorModules

    mods = DoorModules(seed=1, glare_node="kinematics", node_glare=0.6)
    assert mods.provides_recovery is True
    assert mods.module_for("kinematics", "recovery") == mods.recover


def test_p5_to_p7_are_split_by_the_mode_of_p4():
    t = skeleton()
    after = {m: {o.to for g in t.nodes["kinematics"].modes[m].groups for o in g.outcomes} for m in ("autonomous", "manual")}
    assert after == {"autonomous": {"tracking_mode"}, "manual": {"tracking_mode_mb", "placement_mb"}}
    for a, b in (("tracking_mode", "placement"), ("placement", "coverage"), ("tracking_mode_mb", "placement_mb"),
                 ("placement_mb", "coverage_mb")):
        assert int(t.nodes[b].subtask[1:]) == int(t.nodes[a].subtask[1:]) + 1  # P5 -> P6 -> P7
        assert {o.to for md in t.nodes[a].modes.values() for g in md.groups for o in g.outcomes} == {b}
    # a failed coverage goes back to the placement of the same bounds
    assert {g.failure_to for md in t.nodes["coverage_mb"].modes.values() for g in md.groups} == {"placement_mb"}
    assert {g.failure_to for md in t.nodes["coverage"].modes.values() for g in md.groups} == {"placement"}


def test_the_data_plans_run_every_module_after_both_modes_of_its_predecessor():
    from vaplan.sim.disinfection.door_experiment import plan_transitions, uncovered_transitions

    t = skeleton()
    assert uncovered_transitions(t, DATA_PLANS.values()) == set()
    for name in DATA_PLANS:  # none is redundant
        assert uncovered_transitions(t, [p for k, p in DATA_PLANS.items() if k != name]), name
    # the three plans of a skeleton without the split leave, e.g., P6 after a manual P5 unsampled
    old = [("P1", "P2", "P3", "P4", "P5", "P6", "P7"), (), ("P2",)]
    assert ("tracking_mode", "manual", "placement", "autonomous") in uncovered_transitions(t, old)
    # a plain reference: the all-manual plan's path, by hand
    assert ("kinematics", "manual", "placement_mb", "manual") in plan_transitions(t, ())
    assert ("align", "manual", "track", "manual") in plan_transitions(t, ())
    assert not any(a == "target_id" for a, *_ in plan_transitions(t, ()))
