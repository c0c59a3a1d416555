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


def test_every_plan_never_finishing(capsys, tmp_path):
    f = _file(tmp_path, NEVER)
    code, out, _ = run(capsys, "optimum", f, "--json")
    d = json.loads(out)
    assert code == 0 and d["expected_cost"] is None and d["success_probability"] == 0.0
    code, out, _ = run(capsys, "optimum", f)
    assert code == 0 and "never finishes" in out and "nan" not in out
    code, _, err = run(capsys, "check", f)
    assert code == 2 and "no plan ever leaves" in err and "nodes.c" in err


def test_check_warns_about_a_loop_that_traps_a_plan(capsys, tmp_path):
    f = _file(tmp_path, TRAP)
    code, out, _ = run(capsys, "check", f, "--json")
    d = json.loads(out)
    assert code == 0 and d["cyclic"] is True
    assert any("autonomous=[P1, P2] may never finish" in w or "may never finish" in w for w in d["warnings"])


def test_vap_on_a_restarting_chain(capsys, tmp_path):
    f = _file(tmp_path, CHAIN)
    d = json.loads(run(capsys, "vap", f, "--json")[1])
    top = d["levels"][1]
    assert top["autonomous"] == ["X"] and top["expected_cost"] == 2.0 and top["success_probability"] == 1.0
    assert d["levels"][0]["expected_cost"] == 4.0 and d["levels"][0]["success_probability"] == 1.0  # 3 / 0.75
