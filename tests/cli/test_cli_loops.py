"""The planner commands on task graphs with loops: success probability, and plans that never finish."""

from __future__ import annotations

import json

from vaplan.cli import main

TRAP = """\
name: trap
start: a
subtasks: {P1: pick, P2: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 0, next: [{to: b, p: 1}]}, manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {cost: 1, next: [{to: a, p: 1}]}, manual: {cost: 2, next: [{to: g, p: 0.5}], failure_to: b}}
  g: {goal: true}
"""

STUCK = """\
name: stuck
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 0.5}], failure_to: a}, manual: {cost: 2, next: [{to: a, p: 1}]}}
  g: {goal: true}
"""

CHAIN = """\
name: chain
start: a
subtasks: {X: x}
nodes:
  a: {subtask: X, autonomous: {cost: 1, next: [{to: g, p: 0.5}], failure_to: a}, manual: {cost: 3, next: [{to: g, p: 0.75}], failure_to: a}}
  g: {goal: true}
"""


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _file(tmp_path, text, name="t.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def test_cost_of_a_plan_that_never_finishes(capsys, tmp_path):
    f = _file(tmp_path, TRAP)
    code, out, _ = run(capsys, "cost", f, "--autonomous", "P1,P2", "--json")
    d = json.loads(out)
    assert code == 0 and d["expected_cost"] is None and d["success_probability"] == 0.0
    assert "Infinity" not in out and "NaN" not in out
    code, out, _ = run(capsys, "cost", f, "--autonomous", "P1,P2")
    assert code == 0 and "never finishes" in out
    d = json.loads(run(capsys, "cost", f, "--autonomous", "P1", "--json")[1])
    assert d["expected_cost"] == 4.0 and d["success_probability"] == 1.0


def test_levels_and_optimum_report_never_finishing_plans(capsys, tmp_path):
    f = _file(tmp_path, TRAP)
    code, out, _ = run(capsys, "levels", f, "--json")
    d = json.loads(out)
    assert code == 0 and [lv["expected_cost"] for lv in d["levels"]][2] is None
    assert all("success_probability" in lv for lv in d["levels"])
    code, out, _ = run(capsys, "levels", f)
    assert code == 0 and "never finishes" in out and "nan" not in out
    d = json.loads(run(capsys, "optimum", f, "--json")[1])
    assert d["autonomous"] == ["P1"] and d["expected_cost"] == 4.0 and d["success_probability"] == 1.0
    g = _file(tmp_path, STUCK, "s.yaml")
    d = json.loads(run(capsys, "optimum", g, "--json")[1])
    assert d["autonomous"] == ["P1"] and d["expected_cost"] == 2.0


NEVER = """\
name: never
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 0.5}, {to: c, p: 0.5}]}, manual: {cost: 2, next: [{to: c, p: 1}]}}
  c: {fixed: {cost: 0, next: [{to: c, p: 1}]}}
  g: {goal: true}
"""


COMMANDS = [["check"], ["levels"], ["levels", "--json"], ["optimum"], ["optimum", "--json"], ["cost"],
            ["vap"], ["export", "--to", "prism"], ["export", "--to", "behaviortree"], ["sensitivity"],
            ["uncertainty", "--samples", "10"], ["diagnostics"], ["report", "--out", "r.html"], ["simulate", "--optimal", "--trials", "1", "--store", "s.db"],
            ["trials", "synth", "--trials", "1", "-o", "x.csv"]]


def test_every_command_refuses_what_check_refuses(capsys, tmp_path, monkeypatch):
    """A loop no plan leaves: every command gives check's one line (exit 2), none plans or runs it."""
    monkeypatch.chdir(tmp_path)
    f = _file(tmp_path, NEVER)
    want = f"vaplan: error: {f}: nodes.c: a loop that no plan ever leaves (no goal or abort reachable): c"
    for argv in COMMANDS:
        where = 2 if argv[0] == "trials" else 1
        code, out, err = run(capsys, *argv[:where], f, *argv[where:])
        assert (code, err.strip(), out) == (2, want, ""), argv
    assert not (tmp_path / "x.csv").exists()


def test_check_warns_about_a_loop_that_traps_a_plan(capsys, tmp_path):
    f = _file(tmp_path, TRAP)
    code, out, _ = run(capsys, "check", f, "--json")
    d = json.loads(out)
    assert code == 0 and d["cyclic"] is True
    # every plan running P2 autonomously is trapped in a <-> b (P1 does not matter): one class
    assert [w for w in d["warnings"] if w.startswith("loops:")] == [
        "loops: plans running P2 autonomously never leave the loop a, b once there "
        "(e.g. autonomous=[P2] may never finish)"]


def test_vap_on_a_restarting_chain(capsys, tmp_path):
    f = _file(tmp_path, CHAIN)
    d = json.loads(run(capsys, "vap", f, "--json")[1])
    top = d["levels"][1]
    assert top["autonomous"] == ["X"] and top["expected_cost"] == 2.0 and top["success_probability"] == 1.0
    assert d["levels"][0]["expected_cost"] == 4.0 and d["levels"][0]["success_probability"] == 1.0  # 3 / 0.75
