"""`vaplan experiment bin-picking` end to end (tiny: one condition, one operator, one trial)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest  # noqa: E402

from support import require_module
from support.counting import check_thesis_counting

require_module("mujoco")
require_module("cv2")
require_module("pyarrow")

import vaplan  # noqa: E402
from vaplan.cli import main  # noqa: E402
from vaplan.sim.picking import chain_skeleton, skeleton  # noqa: E402


def test_shipped_skeletons_have_the_section_6_1_structure():
    t = skeleton()
    assert t.switchable == ("P1", "P2", "P3", "P4", "P5")
    # P3 precedes an autonomous P1: the autonomous xy mode dispatches into the selection
    assert [o.to for g in t.nodes["xy"].modes["autonomous"].groups for o in g.outcomes] == ["select"]
    assert t.nodes["select"].subtask == "P3" and t.nodes["xy_auto"].subtask == "P1"
    # P2/P4 in either order via a fixed step with two groups, P5 last
    assert len(t.nodes["order"].modes["fixed"].groups) == 2
    assert {t.nodes[n].subtask for n in ("roll_first", "height_second", "height_first", "roll_second")} == {"P2", "P4"}
    assert [o.to for g in t.nodes["grasp"].modes["manual"].groups for o in g.outcomes] == ["G"]
    assert len(vaplan.levels(t).levels) == 6
    assert len(vaplan.vap(chain_skeleton()).ranking) == 5
    # a hard fault goes back to the imaging pose (`home`, a timed fixed step), then restarts at S;
    # the failure itself costs nothing (no assumed restart cost)
    assert [o.to for g in t.nodes["home"].modes["fixed"].groups for o in g.outcomes] == ["S"]
    for nid, node in t.nodes.items():
        for mode in node.modes.values():
            for g in mode.groups:
                if g.failure_probability > 0:
                    assert g.failure_to == "home" and g.failure_cost == 0, nid


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    code = main(["experiment", "bin-picking", "--condition", "cluttered", "--operators", "1", "--trials", "1",
                 "--out", str(out), "--seed", "3", "--max-restarts", "3"])
    return code, out


def test_experiment_writes_summary_report_and_store(run):
    code, out = run
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["condition"] == "cluttered"
    ladder = vaplan.levels(vaplan.load_task(out / "fitted.yaml"))
    assert s["optimal_level"] == ladder.optimal_level
    assert [r["level"] for r in s["levels"]] == list(range(6))
    for r in s["levels"]:
        assert set(r) >= {"level", "predicted", "measured", "n"}
        assert r["n"] == 1 and r["predicted"] > 0 and r["measured"] > 0
        assert abs(r["predicted"] - ladder.levels[r["level"]].expected_cost) < 1e-9
    errs = [(r["measured"] - r["predicted"]) / r["measured"] for r in s["levels"]]
    assert s["average_error"] == pytest.approx(sum(errs) / len(errs))
    assert set(s["autonomous_success"]) == {"P1", "P2", "P3", "P4", "P5"}
    assert set(s["manual_success"]) == {"P1", "P2", "P3", "P4", "P5"}
    assert all(0 <= v <= 1 for v in [*s["autonomous_success"].values(), *s["manual_success"].values()])
    c2 = s["chapter2"]
    assert set(c2["table_2_1"]) == {str(a) for a in range(6)} and set(c2["table_2_2"]) == set(c2["table_2_1"])
    assert c2["table_2_3"]["n"] == 1 and 0 <= c2["table_2_3"]["favoured_a_l"] <= 5
    html = (out / "report.html").read_text()
    assert "<svg" in html and "Av. Error" in html and "Table 2.3" in html
    # every trial went through the store: 3 data phases in both P2/P4 orders + 6 levels + 6 fixed A_L
    # + 1 chosen
    store = vaplan.data.open_store(str(out / "trials.db"))
    ev = store.events()
    ids = set(ev.column("trial_id").to_pylist())
    store.close()
    assert len(ids) == 19
    # each round ran in both orders at the same trial index (the fit sees the whole learning curve)
    data = {t for t in ids if t.startswith("data-")}
    assert {t.replace("-p2first-", "-").replace("-p4first-", "-") for t in data} == {
        "data-auto-op1-001", "data-manual-op1-001", "data-select-op1-001"}
    # (the first node of each order; whether its second node is reached depends on the robot's luck)
    assert {r["node"] for r in ev.to_pylist() if r["trial_id"].startswith("data-auto-")} >= {
        "roll_first", "height_first"}
    # trials run until they finish (or hit the cap): a level trial ends at the goal unless capped
    rows = ev.to_pylist()
    for tid in {r["trial_id"] for r in rows if r["trial_id"].startswith("level")}:
        mine = sorted((r for r in rows if r["trial_id"] == tid), key=lambda r: r["start"])
        assert mine[-1]["next_node"] == "G" or mine[-1]["result"] != "success"
        # the measured cost is the time to finish: every execution, the returns home included
        homes = [r for r in mine if r["node"] == "home"]
        faults = [r for r in mine if r["result"] == "fault"]
        assert len(homes) >= len(faults) - 1
    assert s["capped"] >= 0 and s["restarts"]["levels"] >= 0
    check_thesis_counting(s)
    # the thesis' measure: a first pass ends at the first grasp outcome or fault, so it takes no
    # longer than the trial, and one pass is predicted no dearer than finishing
    for r in s["levels"]:
        assert 0 < r["first_pass"] <= r["measured"] + 1e-9
        assert 0 <= r["first_pass_success"] <= 1
        assert 0 < r["predicted_first_pass"] <= r["predicted"] + 1e-9
        assert 0 < r["predicted_first_pass_success"] <= 1
    errs = [(r["first_pass"] - r["predicted_first_pass"]) / r["first_pass"] for r in s["levels"]]
    assert s["first_pass_average_error"] == pytest.approx(sum(errs) / len(errs))
    # learning: one round here, whose cumulative fit is the main fit
    assert [e["round"] for e in s["learning"]] == [1]
    assert s["learning"][0]["trials"] == 6
    for key in ("autonomous_success", "manual_success", "autonomous_time", "manual_time", "module_n"):
        assert s["learning"][0]["cumulative"][key] == s[key]
        assert s["learning"][0]["this_round"][key] == s[key]
    assert s["learning_stable_from"] == {"this_round": 1, "cumulative": 1,
                                         "thesis_counting": {"this_round": 1, "cumulative": 1}}
    for key in ("autonomous_success", "manual_success", "module_n"):
        assert s["learning"][0]["thesis_counting"]["cumulative"][key] == s["thesis_counting"][key]
    assert "thesis</th>" in html and "first pass" in html and "Learning" in html
    assert html.count("<h3>Fitted from") == 4 and "every round so far, the thesis' counting" in html
    assert s["home_time"] is not None and s["home_time"] >= 0
    assert s["timing"]["sim_seconds"] > 0


@pytest.mark.parametrize("argv, place", [
    (["--condition", "cluttered", "--operators", "0", "--trials", "1"], "--operators"),
    (["--condition", "cluttered", "--operators", "1", "--trials", "0"], "--trials: trials must be an integer >= 1, got 0"),
    (["--condition", "cluttered", "--operators", "1", "--trials", "1", "--workers", "0"],
     "--workers: workers must be an integer >= 1 or None, got 0"),
    (["--condition", "cluttered", "--operators", "1", "--trials", "1", "--max-restarts", "-1"],
     "--max-restarts: max_restarts must be an integer >= 0, got -1"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, argv, place):
    p = subprocess.run([sys.executable, "-m", "vaplan", "experiment", "bin-picking", *argv, "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and place in lines[0] and "Traceback" not in p.stderr


def test_unknown_condition_rejected_by_the_parser(tmp_path):
    p = subprocess.run([sys.executable, "-m", "vaplan", "experiment", "bin-picking", "--condition", "messy",
                        "--operators", "1", "--trials", "1", "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and "messy" in p.stderr


def test_out_that_is_a_file_is_one_line_exit_2(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    p = subprocess.run([sys.executable, "-m", "vaplan", "experiment", "bin-picking", "--condition", "cluttered",
                        "--operators", "1", "--trials", "1", "--out", str(f)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--out" in p.stderr
