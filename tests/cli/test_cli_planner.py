"""The planner commands: exact JSON shapes, tables, plots, exports and argument errors."""

from __future__ import annotations

import json

import pytest

import vaplan
from support.thesis import REGRASP
from vaplan.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_levels_json_is_the_api_dict(capsys, examples_dir):
    f = str(examples_dir / "disinfection.yaml")
    code, out, _ = run(capsys, "levels", f, "--json")
    assert code == 0
    task = vaplan.load_task(f)
    doc = json.loads(out)
    ladder = vaplan.levels(task)
    best = vaplan.optimum(task)
    assert doc == {**ladder.to_dict(), "global_optimum": best.to_dict(),
                   "greedy_gap": ladder.optimal.expected_cost - best.expected_cost}
    assert doc == vaplan.levels(task, with_optimum="auto").to_dict()


def test_levels_table_and_plot(capsys, examples_dir, tmp_path):
    png = tmp_path / "curve.png"
    code, out, _ = run(capsys, "levels", str(examples_dir / "bin_picking_uncluttered.yaml"), "--plot", str(png))
    assert code == 0
    assert "optimal level" in out and "E(start)" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cost_json(capsys, examples_dir):
    f = str(examples_dir / "bin_picking_cluttered.yaml")
    code, out, _ = run(capsys, "cost", f, "--autonomous", "P4,P5", "--json")
    d = json.loads(out)
    task = vaplan.load_task(f)
    assert code == 0 and list(d)[:3] == ["expected_cost", "success_probability", "nodes"]  # additions only
    assert d["semantics"] == "finish"
    assert set(d["nodes"]) == set(task.nodes)
    assert d["autonomous"] == ["P4", "P5"] and d["units"] == task.units
    assert d["node_modes"]["S"] == {"subtask": None, "mode": "fixed"}
    assert {d["node_modes"][n]["mode"] for n in task.nodes_of["P4"]} == {"autonomous"}
    assert d["expected_cost"] == pytest.approx(vaplan.expected_cost(task, ["P4", "P5"]).expected_cost)


def test_cost_unknown_subtask_is_exit_2(capsys, examples_dir):
    f = str(examples_dir / "bin_picking_cluttered.yaml")
    code, _, err = run(capsys, "cost", f, "--autonomous", "P4,P9")
    assert code == 2 and f in err and "--autonomous" in err and "'P9'" in err
    assert len(err.strip().splitlines()) == 1


def test_cost_non_switchable_changes_nothing(capsys, tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text("""
name: t
start: a
subtasks: {A: only manual, B: both}
nodes:
  a: {subtask: A, manual: {cost: 1, next: [{to: b, p: 1}]}}
  b: {subtask: B, autonomous: {cost: 1, next: [{to: g, p: 1}]}, manual: {cost: 4, next: [{to: g, p: 1}]}}
  g: {goal: true}
""")
    a = json.loads(run(capsys, "cost", str(p), "--autonomous", "A", "--json")[1])
    b = json.loads(run(capsys, "cost", str(p), "--json")[1])
    assert a == b and a["expected_cost"] == 5.0
    d = json.loads(run(capsys, "levels", str(p), "--json")[1])
    assert d["fixed"] == {"A": "manual"}


def test_optimum_json_and_methods(capsys, examples_dir):
    f = str(examples_dir / "bin_picking_cluttered.yaml")
    d = json.loads(run(capsys, "optimum", f, "--json")[1])
    assert list(d)[:4] == ["autonomous", "expected_cost", "success_probability", "method"]  # additions only
    assert d["method"] == "branch_and_bound" and d["semantics"] == "finish"
    ladder = vaplan.levels(vaplan.load_task(f))
    assert d["vap_optimal_level"] == ladder.optimal_level
    assert d["vap_optimal_cost"] == pytest.approx(ladder.optimal.expected_cost)
    assert d["greedy_gap"] == pytest.approx(ladder.optimal.expected_cost - d["expected_cost"], abs=1e-9)
    e = json.loads(run(capsys, "optimum", f, "--json", "--method", "exhaustive")[1])
    assert e["expected_cost"] == pytest.approx(d["expected_cost"])
    code, _, err = run(capsys, "optimum", f, "--method", "bellman")
    assert code == 2 and "branch_and_bound" in err


def test_vap_json(capsys, examples_dir):
    d = json.loads(run(capsys, "vap", str(examples_dir / "pick_and_place_vap.yaml"), "--json")[1])
    assert list(d) == ["ranking", "levels", "mislabel", "semantics"]
    assert list(d["levels"][0]) == ["level", "autonomous", "one_pass_probability", "success_probability", "total_cost",
                                    "expected_cost"]
    code, _, err = run(capsys, "vap", str(examples_dir / "disinfection.yaml"))
    assert code == 2 and "disinfection.yaml" in err


def test_check(capsys, examples_dir):
    code, out, _ = run(capsys, "check", str(examples_dir / "bin_picking_uncluttered.yaml"), "--json")
    d = json.loads(out)
    assert code == 0 and d["repeated"] == ["P2", "P4"] and d["switchable"] == ["P1", "P2", "P3", "P4", "P5"]


def test_export_prism(capsys, examples_dir, tmp_path):
    f = str(examples_dir / "disinfection.yaml")
    out = tmp_path / "m.prism"
    assert run(capsys, "export", f, "--autonomous", "P3", "--to", "prism", "-o", str(out))[0] == 0
    text = out.read_text()
    assert text.splitlines()[3] == "mdp" and 'rewards "cost"' in text
    code, stdout, _ = run(capsys, "export", str(examples_dir / "pick_and_place_vap.yaml"), "--plan", "optimum", "--to", "prism")
    assert code == 0 and "\ndtmc\n" in stdout


def test_bad_arguments_are_exit_2(capsys, examples_dir):
    with pytest.raises(SystemExit) as exc:
        main(["levels"])
    assert exc.value.code == 2
    code, _, err = run(capsys, "export", str(examples_dir / "disinfection.yaml"), "--plan", "level:99", "--to", "prism")
    assert code == 2 and "--plan: level must be an integer in [0, 7], got 99" in err
    for bad, shown in (("-1", "-1"), ("x", "'x'")):  # -1 is not the last level
        code, _, err = run(capsys, "export", str(examples_dir / "disinfection.yaml"), "--plan", f"level:{bad}",
                           "--to", "prism")
        assert code == 2 and f"--plan: level must be an integer in [0, 7], got {shown}" in err


def test_levels_skips_a_costly_global_optimum(capsys, examples_dir, monkeypatch):
    from vaplan.planners import vapplus

    monkeypatch.setattr(vapplus, "OPTIMUM_MAX_REPEATED", 1)  # bin picking repeats P2 and P4
    code, out, _ = run(capsys, "levels", str(examples_dir / "bin_picking_cluttered.yaml"))
    assert code == 0 and "run `vaplan optimum`" in out


# -- the two readings (--semantics) ------------------------------------------------------------------
@pytest.mark.parametrize("semantics", ["finish", "thesis"])
def test_semantics_json_is_the_api_dict(capsys, examples_dir, semantics):
    f = str(examples_dir / "pick_with_resets.yaml")
    task = vaplan.load_task(f)
    d = json.loads(run(capsys, "levels", f, "--json", "--semantics", semantics)[1])
    ladder, best = vaplan.levels(task, semantics=semantics), vaplan.optimum(task, semantics=semantics)
    assert d == {**ladder.to_dict(), "global_optimum": best.to_dict(),
                 "greedy_gap": ladder.optimal.expected_cost - best.expected_cost}
    assert d["semantics"] == d["global_optimum"]["semantics"] == semantics
    o = json.loads(run(capsys, "optimum", f, "--json", "--semantics", semantics)[1])
    assert {k: o[k] for k in best.to_dict()} == best.to_dict()
    c = json.loads(run(capsys, "cost", f, "--optimal", "--json", "--semantics", semantics)[1])
    assert c["semantics"] == semantics
    assert c["expected_cost"] == pytest.approx(ladder.optimal.expected_cost)  # --optimal: that reading's level
    assert ("failure_costs" in c) == (semantics == "thesis")
    v = json.loads(run(capsys, "vap", str(examples_dir / "pick_and_place_vap.yaml"), "--json", "--semantics", semantics)[1])
    assert v["semantics"] == semantics


def test_cost_names_the_thesis_failure_costs(capsys, examples_dir):
    f = str(examples_dir / "pick_with_resets.yaml")
    d = json.loads(run(capsys, "cost", f, "--autonomous", "locate,grasp", "--json", "--semantics", "thesis")[1])
    assert d["failure_costs"] == [
        {"path": "nodes.find.autonomous.failure_cost", "failure_probability": pytest.approx(0.1), "cost": 10.0,
         "rule": "given", "to": None},
        {"path": "nodes.take.autonomous.failure_cost", "failure_probability": pytest.approx(0.4), "cost": 10.0,
         "rule": "given", "to": None}]
    code, out, _ = run(capsys, "cost", f, "--autonomous", "locate,grasp", "--semantics", "thesis")
    assert code == 0 and "C_F" in out and "the file's failure_cost" in out and "thesis reading" in out


def test_the_default_reading_is_finish(capsys, examples_dir):
    f = str(examples_dir / "pick_with_resets.yaml")
    assert run(capsys, "levels", f, "--json")[1] == run(capsys, "levels", f, "--json", "--semantics", "finish")[1]
    with pytest.raises(SystemExit) as exc:
        main(["levels", f, "--semantics", "thesys"])
    assert exc.value.code == 2
    assert "--semantics" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["levels", "cost", "optimum"])
def test_an_outcome_cycle_has_no_thesis_reading(capsys, tmp_path, command):
    p = tmp_path / "regrasp.yaml"
    p.write_text(REGRASP)
    code, out, err = run(capsys, command, str(p), "--semantics", "thesis")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1
    assert "regrasp.yaml" in err and "no thesis reading" in err and "grasp -> check -> grasp" in err
    assert "--method" not in err
    assert run(capsys, command, str(p))[0] == 0  # the finish reading solves it


def test_vap_prints_eq_2_6_and_the_finish_probability(capsys, examples_dir):
    f = str(examples_dir / "pick_and_place_vap.yaml")
    code, out, _ = run(capsys, "vap", f)
    res = vaplan.vap(vaplan.load_task(f))
    assert code == 0 and "P(goal) (2.6)" in out and "P(goal) finish" in out and "(2.4)" in out
    assert f"{res.levels[3].one_pass_probability:.4f}" in out  # the one-pass product, not 1.0
    assert res.levels[3].one_pass_probability < 0.6 and res.levels[3].success_probability == pytest.approx(1.0)


def test_export_under_the_thesis_reading(capsys, examples_dir):
    """A failure with a cost goes back to the start in the finish model, to the absorbing failure
    state in the thesis model."""
    f = str(examples_dir / "pick_with_resets.yaml")
    args = ("export", f, "--autonomous", "locate,grasp", "--to", "prism")
    finish = run(capsys, *args)[1]
    thesis = run(capsys, *args, "--semantics", "thesis")[1]
    find = [ln for ln in finish.splitlines() if ln.startswith("  [n1g0]")]
    assert find and "(s'=0)" in find[0]
    find = [ln for ln in thesis.splitlines() if ln.startswith("  [n1g0]")]
    assert find and "(s'=0)" not in find[0] and "(s'=4)" in find[0]
