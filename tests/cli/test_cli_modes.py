"""The commands on files with modes and contexts of their own: ``--plan subtask=mode``, ``--context``,
``vaplan contexts`` (its exact JSON) and the one-line errors (exit 2)."""

from __future__ import annotations

import json

import pytest

import vaplan
from vaplan.cli import main

GRADED = """
name: graded
units: s
modes: {manual: 0, assisted: 0.5, autonomous: 1}
contexts:
  clear: {p: 0.7}
  glare:
    p: 0.3
    changes:
      nodes.a.autonomous.next[0].p: 0.4
start: a
subtasks: {P1: detect, P6: cover}
nodes:
  a: {subtask: P1, autonomous: {cost: 1, next: [{to: b, p: 0.9}], failure_cost: 20},
      manual: {cost: 5, next: [{to: b, p: 1}]}}
  b: {subtask: P6, manual: {cost: 4, next: [{to: g, p: 1}]}, assisted: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


@pytest.fixture
def graded(tmp_path):
    f = tmp_path / "graded.yaml"
    f.write_text(GRADED)
    return str(f)


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cost_takes_a_modes_plan(capsys, graded):
    code, out, _ = run(capsys, "cost", graded, "--plan", "P1=autonomous,P6=assisted", "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc["modes"] == {"P1": "autonomous", "P6": "assisted"} and doc["autonomous"] == ["P1"]
    assert doc["expected_cost"] == pytest.approx(1 + 0.1 * 20 + 0.9 * 2)
    assert doc["node_modes"]["b"] == {"subtask": "P6", "mode": "assisted"}
    # --autonomous: the listed at the highest degree, the rest at the lowest; b offers no autonomous
    # mode: it runs assisted, the nearest to 1
    code, out, _ = run(capsys, "cost", graded, "--autonomous", "P1,P6", "--json")
    doc = json.loads(out)
    assert doc["modes"] == {"P1": "autonomous", "P6": "autonomous"}
    assert doc["node_modes"]["b"]["mode"] == "assisted"
    code, out, _ = run(capsys, "cost", graded, "--plan", "P6=assisted")
    assert code == 0 and "P6=assisted" in out


def test_cost_under_a_context(capsys, graded):
    code, out, _ = run(capsys, "cost", graded, "--autonomous", "P1", "--context", "glare", "--json")
    assert json.loads(out)["expected_cost"] == pytest.approx(1 + 0.6 * 20 + 0.4 * 4)
    code, out, _ = run(capsys, "cost", graded, "--autonomous", "P1", "--context", "default", "--json")
    assert json.loads(out)["expected_cost"] == pytest.approx(1 + 0.1 * 20 + 0.9 * 4)


def test_levels_and_optimum_report_modes_and_a_given_plan(capsys, graded):
    code, out, _ = run(capsys, "levels", graded, "--json")
    doc = json.loads(out)
    assert doc["levels"][0]["modes"] == {"P1": "manual", "P6": "manual"}
    assert doc["levels"][-1]["modes"] == {"P1": "autonomous", "P6": "assisted"}
    assert doc["global_optimum"]["modes"] == {"P1": "autonomous", "P6": "assisted"}
    code, out, _ = run(capsys, "optimum", graded, "--json", "--plan", "P6=assisted", "--context", "glare")
    doc = json.loads(out)
    assert doc["modes"] == {"P1": "manual", "P6": "assisted"}  # glare: the detector is worse than the person
    assert doc["plan"] == {"autonomous": [], "modes": {"P1": "manual", "P6": "assisted"},
                           "expected_cost": pytest.approx(7.0), "success_probability": 1.0}
    code, out, _ = run(capsys, "levels", graded)
    assert code == 0 and "A: assisted (0.5)" in out


def test_contexts_json_is_exactly_the_documented_shape(capsys, graded):
    code, out, _ = run(capsys, "contexts", graded, "--json")
    assert code == 0
    doc = json.loads(out)
    assert doc == {
        "contexts": [{"name": "clear", "p": 0.7, "modes": {"P1": "autonomous", "P6": "assisted"},
                      "expected_cost": pytest.approx(1 + 0.1 * 20 + 0.9 * 2)},
                     {"name": "glare", "p": 0.3, "modes": {"P1": "manual", "P6": "assisted"}, "expected_cost": 7.0}],
        "blind": {"modes": {"P1": "manual", "P6": "assisted"}, "expected_cost": 7.0},
        "aware_expected_cost": pytest.approx(0.7 * 4.8 + 0.3 * 7),
        "value_of_scene_analysis": pytest.approx(7 - (0.7 * 4.8 + 0.3 * 7)),
    }
    code, out, _ = run(capsys, "contexts", graded, "--json", "--accuracy", "0.8")
    doc = json.loads(out)
    assert list(doc)[-2:] == ["accuracy", "value_at_accuracy"] and doc["accuracy"] == 0.8
    glare_wrong = 1 + 0.6 * 20 + 0.4 * 2  # the clear plan run in glare
    e = 0.7 * (0.8 * 4.8 + 0.2 * 7) + 0.3 * (0.8 * 7 + 0.2 * glare_wrong)
    assert doc["value_at_accuracy"] == pytest.approx(7 - e)
    code, out, _ = run(capsys, "contexts", graded)
    assert code == 0 and "value of scene analysis" in out


BAD = [
    (("cost", "--plan", "P1=asisted"), "--plan: P1=asisted: undeclared mode; did you mean 'assisted'?"),
    (("cost", "--plan", "P9=manual"), "--plan: unknown subtask 'P9'"),
    (("cost", "--plan", "P1=manual,P1=assisted"), "--plan: subtask 'P1' given twice"),
    (("cost", "--plan", "P1="), "--plan: 'P1=': give subtask=mode pairs"),
    (("cost", "--context", "glar"), "--context: unknown context 'glar'; did you mean 'glare'?"),
    (("levels", "--context", "fog"), "--context: unknown context 'fog'"),
    (("contexts", "--accuracy", "2"), "--accuracy: must be a number in [0, 1], got 2.0"),
    (("export", "--to", "dot", "--plan", "P6=asisted"), "--plan: P6=asisted: undeclared mode; did you mean 'assisted'?"),
    (("export", "--to", "behaviortree", "--plan", "P9=manual"), "--plan: unknown subtask 'P9'"),
    (("draw", "--plan", "P1=autonomus"), "--plan: P1=autonomus: undeclared mode; did you mean 'autonomous'?"),
    (("sensitivity", "--handover", "nodes.a.autonomous.cost"),
     "--handover: --handover handles files with the modes autonomous and manual only"),
    (("sensitivity", "--plot", "x.png"), "--plot: --plot handles files with the modes autonomous and manual only"),
]


@pytest.mark.parametrize("argv, message", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_one_line_naming_the_file_and_the_flag_exit_2(capsys, graded, argv, message):
    code, _, err = run(capsys, argv[0], graded, *argv[1:])
    assert code == 2
    assert err.strip().count("\n") == 0, err
    assert f"{graded}: {message}" in err, err


def test_contexts_on_a_file_without_them(capsys, examples_dir):
    f = str(examples_dir / "disinfection.yaml")
    code, _, err = run(capsys, "contexts", f)
    assert code == 2 and f"{f}: contexts: the task declares no contexts" in err


def test_the_scenes_example(capsys, examples_dir):
    f = str(examples_dir / "disinfection_scenes.yaml")
    code, out, _ = run(capsys, "contexts", f, "--json", "--accuracy", "0.9")
    doc = json.loads(out)
    task = vaplan.load_task(f)
    assert [c["name"] for c in doc["contexts"]] == list(task.contexts)
    assert doc["contexts"][0]["modes"]["P6"] == "assisted" and doc["contexts"][1]["modes"]["P6"] == "manual"
    assert doc["value_of_scene_analysis"] > 0 and 0 < doc["value_at_accuracy"] < doc["value_of_scene_analysis"]


def test_prism_exports_a_modes_plan_with_its_modes_named(capsys, graded):
    from vaplan.export import to_prism
    from vaplan.model import fixed_view

    code, out, _ = run(capsys, "export", graded, "--to", "prism", "--plan", "P1=autonomous,P6=autonomous")
    assert code == 0
    assert "// plan: modes P1=autonomous, P6=assisted" in out  # b runs assisted, the nearest to 1
    assert "(P6: assisted)" in out and "(P1: autonomous)" in out
    # the same chain as the plan's two-mode view (every node's one mode as manual), names aside
    task = vaplan.load_task(graded)
    plain = to_prism(fixed_view(task, {"P1": "autonomous", "P6": "autonomous"}), [])

    def chain(text):
        return [ln for ln in text.splitlines() if ln.startswith("  [") or ln.startswith("rewards")]

    assert chain(out) == chain(plain)


def test_convert_keeps_modes_and_contexts_in_json_and_refuses_the_binary_form(capsys, graded, tmp_path):
    out = tmp_path / "g.json"
    code, _, _ = run(capsys, "convert", graded, str(out))
    assert code == 0
    a, b = vaplan.load_task(out), vaplan.load_task(graded)
    assert (a.nodes, dict(a.modes), dict(a.contexts)) == (b.nodes, dict(b.modes), dict(b.contexts))
    npz = tmp_path / "g.vaplan.npz"
    code, _, err = run(capsys, "convert", graded, str(npz))
    assert code == 2 and f"{npz}: the binary form holds tasks with the modes autonomous and manual" in err
    assert not npz.exists()
