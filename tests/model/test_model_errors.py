"""Every input rule of the vaplan/1 format: a clear one-line error naming the file and the place."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

import vaplan
from vaplan.cli import main

GOOD = """\
name: t
start: s
subtasks: {A: first, B: second}
nodes:
  s: {fixed: {next: [{to: a, p: 1}]}}
  a:
    subtask: A
    autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10}
    manual: {cost: 5, next: [{to: b, p: 1}]}
  b:
    subtask: B
    autonomous: {cost: 1, groups: [{next: [{to: g, p: 0.5}], failure_cost: 3}]}
    manual: {cost: 3, next: [{to: g, p: 1}]}
  g: {goal: true}
"""


def _edit(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


# (case id, file text, expected place, expected message fragment)
BAD = [
    ("duplicate-key", _edit("  g: {goal: true}", "  g: {goal: true}\n  g: {goal: true}"), "nodes.g", "duplicate key"),
    ("unknown-key", _edit("cost: 2,", "cots: 2,"), "nodes.a.autonomous.cots", "did you mean 'cost'"),
    ("unknown-top-key", _edit("name: t", "name: t\nnmae: x"), "nmae", "did you mean 'name'"),
    ("wrong-type-cost", _edit("cost: 2,", "cost: two,"), "nodes.a.autonomous.cost", "must be a number"),
    ("string-number", _edit("cost: 2,", "cost: '2',"), "nodes.a.autonomous.cost", "must be a number"),
    ("bool-id", _edit("subtask: A\n", "subtask: true\n"), "nodes.a.subtask", "must not be a boolean"),
    ("null-id", _edit("start: s", "start: null"), "start", "must not be a null"),
    ("nan", _edit("cost: 2,", "cost: .nan,"), "nodes.a.autonomous.cost", "finite"),
    ("inf", _edit("cost: 2,", "cost: .inf,"), "nodes.a.autonomous.cost", "finite"),
    ("negative-cost", _edit("cost: 2,", "cost: -2,"), "nodes.a.autonomous.cost", "must be >= 0"),
    ("negative-failure-cost", _edit("failure_cost: 10", "failure_cost: -1"), "nodes.a.autonomous.failure_cost", ">= 0"),
    ("p-zero", _edit("p: 0.9", "p: 0"), "nodes.a.autonomous.next[0].p", "(0, 1]"),
    ("p-over-one", _edit("p: 0.9", "p: 1.2"), "nodes.a.autonomous.next[0].p", "(0, 1]"),
    ("group-sum", _edit("next: [{to: b, p: 0.9}]", "next: [{to: b, p: 0.6}, {to: g, p: 0.5}]"), "nodes.a.autonomous.next", "sum to 1.1"),
    ("unknown-node", _edit("{to: b, p: 0.9}", "{to: bb, p: 0.9}"), "nodes.a.autonomous.next[0].to", "unknown node 'bb'"),
    ("unknown-subtask", _edit("subtask: A\n", "subtask: Q\n"), "nodes.a.subtask", "unknown subtask 'Q'"),
    ("goal-not-true", _edit("g: {goal: true}", "g: {goal: false}"), "nodes.g.goal", "must be true"),
    ("goal-mixed", _edit("g: {goal: true}", "g: {goal: true, subtask: A}"), "nodes.g", "must not also have subtask"),
    ("fixed-mixed", _edit("s: {fixed: {next: [{to: a, p: 1}]}}", "s: {fixed: {next: [{to: a, p: 1}]}, subtask: A}"), "nodes.s", "must not also have"),
    ("empty-groups", _edit("groups: [{next: [{to: g, p: 0.5}], failure_cost: 3}]", "groups: []"), "nodes.b.autonomous.groups", "must not be empty"),
    ("failure-cost-beside-groups", _edit("cost: 1, groups:", "cost: 1, failure_cost: 2, groups:"), "nodes.b.autonomous.failure_cost", "beside groups"),
    ("next-and-groups", _edit("manual: {cost: 3, next: [{to: g, p: 1}]}", "manual: {cost: 3, next: [{to: g, p: 1}], groups: [{next: []}]}"), "nodes.b.manual", "exactly one of next, groups"),
    ("no-modes", _edit("    manual: {cost: 3, next: [{to: g, p: 1}]}\n", "").replace("    autonomous: {cost: 1, groups: [{next: [{to: g, p: 0.5}], failure_cost: 3}]}\n", ""), "nodes.b", "at least one of autonomous, manual"),
    ("start-not-node", _edit("start: s", "start: x"), "start", "'x' is not a node"),
    ("loop-never-left", _edit("manual: {cost: 3, next: [{to: g, p: 1}]}", "manual: {cost: 3, next: [{to: b, p: 1}]}")
     .replace("groups: [{next: [{to: g, p: 0.5}], failure_cost: 3}]", "groups: [{next: [{to: b, p: 1}]}]"), "nodes.b",
     "no plan ever leaves (no goal or abort reachable): b"),
    ("failure-to-unknown", _edit("failure_cost: 10", "failure_cost: 10, failure_to: aa"), "nodes.a.autonomous.failure_to", "unknown node 'aa'; did you mean 'a'?"),
    ("failure-to-beside-groups", _edit("cost: 1, groups:", "cost: 1, failure_to: a, groups:"), "nodes.b.autonomous.failure_to", "beside groups"),
    ("failure-to-in-group-unknown", _edit("failure_cost: 3}]", "failure_cost: 3, failure_to: x}]"), "nodes.b.autonomous.groups[0].failure_to", "unknown node 'x'"),
    ("missing-name", GOOD.replace("name: t\n", ""), "name", "required"),
    ("bad-format", "format: vaplan/2\n" + GOOD, "format", "must be 'vaplan/1'"),
    ("not-a-mapping", "- a\n- b\n", "", "must be a mapping"),
    ("yaml-syntax", GOOD.replace("subtasks: {A: first, B: second}", "subtasks: {A: first, B: second"), "line", "invalid YAML"),
    ("merge-key", GOOD.replace("  g: {goal: true}", "  g: {<<: {goal: true}}"), "line", "merge keys"),
]


@pytest.mark.parametrize("case,text,place,fragment", BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_naming_file_and_place(tmp_path, capsys, case, text, place, fragment):
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    code = main(["check", str(path)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert str(path) in err
    assert place in err and fragment in err, err


def test_valid_file_loads_with_ids_as_strings(tmp_path):
    text = GOOD.replace("A: first", "no: first").replace("subtask: A", "subtask: no").replace("B: second", "1: second").replace("subtask: B", "subtask: 1")
    p = tmp_path / "t.yaml"
    p.write_text(text + "\n")
    task = vaplan.load_task(p)
    assert list(task.subtasks) == ["no", "1"]
    assert task.nodes["b"].subtask == "1"


def test_scientific_notation_is_a_number(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text(_edit("p: 0.9", "p: 1e-05"))
    task = vaplan.load_task(p)
    assert task.nodes["a"].modes["autonomous"].groups[0].outcomes[0].p == pytest.approx(1e-5)


def test_json_rules(tmp_path, capsys):
    doc = {"name": "j", "start": "a", "subtasks": {"A": ""},
           "nodes": {"a": {"subtask": "A", "manual": {"next": [{"to": "g", "p": 1}]}}, "g": {"goal": True}}}
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps(doc))
    assert vaplan.load_task(ok).switchable == ()
    dup = tmp_path / "dup.json"
    dup.write_text('{"name": "j", "name": "k", "start": "a", "subtasks": {}, "nodes": {}}')
    assert main(["check", str(dup)]) == 2
    assert "name: duplicate key" in capsys.readouterr().err
    nan = tmp_path / "nan.json"
    nan.write_text(json.dumps(doc).replace('"p": 1', '"p": NaN'))
    assert main(["check", str(nan)]) == 2
    assert "nodes.a.manual.next[0].p: must be a finite number" in capsys.readouterr().err


def test_warnings_for_unreachable_and_unused(tmp_path):
    text = GOOD.replace("B: second}", "B: second, C: unused}") + "  orphan: {goal: true}\n"
    p = tmp_path / "w.yaml"
    p.write_text(text)
    with pytest.warns(vaplan.VaplanWarning) as rec:
        vaplan.load_task(p)
    msgs = " ".join(str(w.message) for w in rec)
    assert "unreachable from start: orphan" in msgs and "not used by any node: C" in msgs


def test_alias_bomb_is_refused_quickly(tmp_path, capsys):
    lines = ['a0: &a0 ["x", "x", "x", "x", "x", "x", "x", "x", "x", "x"]']
    for i in range(1, 12):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]")
    p = tmp_path / "bomb.yaml"
    p.write_text("\n".join(lines) + "\n")
    assert main(["check", str(p)]) == 2
    assert "alias" in capsys.readouterr().err


def test_oversize_file_is_refused(tmp_path, capsys, monkeypatch):
    from vaplan.model import _read

    monkeypatch.setattr(_read, "MAX_YAML_BYTES", 100)
    p = tmp_path / "big.yaml"
    p.write_text(GOOD)
    assert main(["check", str(p)]) == 2
    assert "over the" in capsys.readouterr().err


def test_missing_file(capsys, tmp_path):
    assert main(["check", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read file" in capsys.readouterr().err


def test_cli_process_has_no_traceback(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(_edit("p: 0.9", "p: 1.2"))
    r = subprocess.run([sys.executable, "-m", "vaplan", "levels", str(p)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.strip() == f"vaplan: error: {p}: nodes.a.autonomous.next[0].p: must be in (0, 1], got 1.2"


def test_annotations_are_validated_and_kept(tmp_path):
    text = _edit("autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10}",
                 "autonomous: {cost: 2, n: 12, cost_ci: [1.5, 2.5], x-lab: {rig: 3},"
                 " next: [{to: b, p: 0.9, p_ci: [0.7, 0.97], n: 12}], failure_cost: 10}")
    p = tmp_path / "a.yaml"
    p.write_text(text)
    m = vaplan.load_task(p).nodes["a"].modes["autonomous"]
    assert m.annotations["n"] == 12 and m.annotations["cost_ci"] == (1.5, 2.5)
    assert m.annotations["x-lab"] == {"rig": 3}
    assert m.groups[0].outcomes[0].annotations["p_ci"] == (0.7, 0.97)
    bad = tmp_path / "b.yaml"
    bad.write_text(text.replace("cost_ci: [1.5, 2.5]", "cost_ci: [2.5, 1.5]"))
    with pytest.raises(vaplan.TaskFormatError, match=r"nodes\.a\.autonomous\.cost_ci: low must be <= high"):
        vaplan.load_task(bad)


def test_round_trip_through_writer(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text(GOOD)
    task = vaplan.load_task(p)
    for name in ("out.yaml", "out.json"):
        out = tmp_path / name
        vaplan.write_task(task, out, header="written by a test")
        again = vaplan.load_task(out)
        assert again.nodes == task.nodes and again.subtasks == task.subtasks and again.start == task.start


def test_task_is_immutable():
    task = vaplan.loads_task(textwrap.dedent(GOOD))
    with pytest.raises(AttributeError):
        task.name = "x"
    with pytest.raises(TypeError):
        task.nodes["a"] = None
