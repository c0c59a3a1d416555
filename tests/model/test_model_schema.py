"""The JSON Schema of vaplan/1: derived from the validator's tables (they cannot drift), accepted by
jsonschema as a draft 2020-12 schema, passed by every file vaplan accepts, failed by bad files the
schema can describe; published as docs/vaplan-1.schema.json; ``vaplan schema`` and ``vaplan init``."""

from __future__ import annotations

import io
import json
import pathlib

import pytest
from hypothesis import given, settings
from ruamel.yaml import YAML

import vaplan
from support import require_module
from vaplan.cli import main
from vaplan.model import _schema, _validate, json_schema, task_to_dict
from vaplan.testing import TOY_TASKS, tasks

ROOT = pathlib.Path(__file__).resolve().parents[2]
jsonschema = require_module("jsonschema", hint="pip install 'vaplan[test]'")


def validator():
    schema = json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def load_yaml(text: str):
    """The document as an editor's YAML 1.2 language server reads it."""
    return YAML(typ="safe", pure=True).load(io.StringIO(text))


def test_the_published_schema_is_the_generated_one():
    published = json.loads((ROOT / "docs" / "vaplan-1.schema.json").read_text())
    assert published == json_schema(), "docs/vaplan-1.schema.json is stale: vaplan schema -o docs/vaplan-1.schema.json"


def test_every_key_of_the_validator_has_a_schema_value(monkeypatch):
    assert {k: set(v) for k, v in _schema.VALUES.items() if k != "annotation"} == \
        {k: set(v) for k, v in _validate.SCHEMA.items()}
    monkeypatch.setitem(_validate.SCHEMA, "outcome", (*_validate.SCHEMA["outcome"], "weight"))
    with pytest.raises(RuntimeError, match="outcome keys"):
        json_schema()
    monkeypatch.undo()
    monkeypatch.setitem(_validate.ANNOTATIONS, "seen", "date")
    with pytest.raises(RuntimeError, match="annotation kinds"):
        json_schema()


@pytest.mark.parametrize("path", sorted((ROOT / "examples").glob("*.yaml")) + [ROOT / "tests/runtime/toy_chain.yaml"],
                         ids=lambda p: p.name)
def test_the_examples_pass(path):
    errors = [e.message for e in validator().iter_errors(load_yaml(path.read_text()))]
    assert errors == []


@settings(max_examples=60, deadline=None)
@given(tasks(group_prob=0.4, loop_prob=0.3))
def test_every_file_vaplan_writes_passes(task):
    assert list(validator().iter_errors(json.loads(json.dumps(task_to_dict(task))))) == []


def test_a_fitted_file_passes(tmp_path):
    from vaplan.data import fit, synth

    task = vaplan.loads_task(TOY_TASKS["pick"])
    fitted = fit(task, synth(task, trials=30, seed=1)).task
    vaplan.write_task(fitted, tmp_path / "f.yaml")
    assert list(validator().iter_errors(load_yaml((tmp_path / "f.yaml").read_text()))) == []


PICK = TOY_TASKS["pick"]

BAD = [  # (case, edit of the tutorial's pick, the place the schema names)
    ("unknown key", ("cost: 2,", "cots: 2,"), "cots"),
    ("unknown top-level key", ("units: s", "units: s\nunit: s"), "unit"),
    ("cost not a number", ("cost: 2,", "cost: two,"), "two"),
    ("negative cost", ("cost: 2,", "cost: -2,"), "-2"),
    ("p zero", ("p: 0.9}", "p: 0}"), "0"),
    ("p over one", ("p: 0.9}", "p: 1.2}"), "1.2"),
    ("negative failure cost", ("failure_cost: 15, failure_to: S}", "failure_cost: -1, failure_to: S}"), "-1"),
    ("boolean id", ("subtask: locate", "subtask: true"), "True"),
    ("goal not true", ("G: {goal: true}", "G: {goal: false}"), "True was expected"),
    ("goal with a subtask", ("G: {goal: true}", "G: {goal: true, subtask: grasp}"), "goal"),
    ("fixed with a mode", ("S: {fixed:", "S: {manual: {next: []}, fixed:"), "fixed"),
    ("no mode", ("    autonomous: {cost: 2, next: [{to: take, p: 0.9}], failure_cost: 15, failure_to: S}\n"
                 "    manual: {cost: 6, next: [{to: take, p: 0.99}], failure_cost: 15, failure_to: S}\n", ""), None),
    ("missing name", ("name: Pick\n", ""), "name"),
    ("bad format", ("format: vaplan/1", "format: vaplan/2"), "vaplan/1"),
    ("next and groups", ("cost: 6, next:", "cost: 6, groups: [{next: []}], next:"), None),
    ("empty groups", ("cost: 6, next: [{to: take, p: 0.99}], failure_cost: 15, failure_to: S}",
                      "cost: 6, groups: []}"), "[]"),
    ("failure_to beside groups", ("cost: 6, next: [{to: take, p: 0.99}], failure_cost: 15, failure_to: S}",
                                  "cost: 6, failure_to: S, groups: [{next: [{to: take, p: 0.99}]}]}"), None),
    ("outcome without p", ("{to: take, p: 0.9}", "{to: take}"), "'p'"),
    ("interval of one value", ("{to: take, p: 0.9}", "{to: take, p: 0.9, p_ci: [0.8]}"), "[0.8]"),
    ("count not an integer", ("{to: take, p: 0.9}", "{to: take, p: 0.9, n: 2.5}"), "2.5"),
    ("no nodes", (PICK[PICK.index("nodes:"):], "nodes: {}\n"), "{}"),
]


@pytest.mark.parametrize("case, edit, shown", BAD, ids=[b[0] for b in BAD])
def test_bad_files_fail_the_schema_and_vaplan_check(tmp_path, capsys, case, edit, shown):
    old, new = edit
    assert old in PICK
    text = PICK.replace(old, new, 1)
    errors = list(validator().iter_errors(load_yaml(text)))
    assert errors, case
    if shown is not None:
        assert any(shown in e.message for e in errors) or any(shown in str(e.path) for e in errors), \
            [e.message for e in errors]
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    assert main(["check", str(f)]) == 2  # and the validator refuses it too
    capsys.readouterr()


def test_vaplan_schema_prints_or_writes_it(tmp_path, capsys):
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == json_schema()
    out = tmp_path / "s.json"
    assert main(["schema", "-o", str(out)]) == 0
    assert f"written to {out}" in capsys.readouterr().err
    assert json.loads(out.read_text()) == json_schema()


def test_vaplan_init_writes_a_commented_file_check_accepts(tmp_path, capsys):
    f = tmp_path / "my_cell.yaml"
    assert main(["init", str(f)]) == 0
    assert f"written to {f}" in capsys.readouterr().err
    text = f.read_text()
    assert text.startswith("# my_cell.yaml: a vaplan task file") and text.count("\n#") >= 8
    assert main(["check", str(f), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["task"] == "my cell" and summary["warnings"] == []
    assert list(validator().iter_errors(load_yaml(text))) == []
    # it is the tutorial's task, comments aside
    assert task_to_dict(vaplan.load_task(f)) == {**task_to_dict(vaplan.loads_task(PICK)), "name": "my cell"}


def test_vaplan_init_never_overwrites(tmp_path, capsys):
    f = tmp_path / "t.yaml"
    f.write_text("mine\n")
    assert main(["init", str(f)]) == 2
    assert capsys.readouterr().err.strip() == f"vaplan: error: {f}: exists; refusing to overwrite it"
    assert f.read_text() == "mine\n"
    link = tmp_path / "l.yaml"
    link.symlink_to(tmp_path / "nowhere.yaml")  # a dangling link is not followed either
    assert main(["init", str(link)]) == 2 and not (tmp_path / "nowhere.yaml").exists()
    capsys.readouterr()
    assert main(["init", str(tmp_path / "t.json")]) == 2
    assert "unsupported extension" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.yaml", "t.yaml"]  # no temporary left
