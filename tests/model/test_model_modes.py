"""The ``modes:`` and ``contexts:`` keys of ``vaplan/1``: what they accept, what they refuse (one line
naming the file and the key path, with the nearest name), and files with neither keeping every number."""

from __future__ import annotations

import json
import pickle

import pytest
from hypothesis import HealthCheck, given, settings

import vaplan
from vaplan.errors import TaskFormatError
from vaplan.model import (
    DEFAULT_MODES,
    choices,
    dump_task,
    json_schema,
    loads_task,
    parse_task,
    task_to_dict,
)
from vaplan.testing import modes_tasks, random_modes_dict

GRADED = """
name: graded
modes: {manual: 0, assisted: 0.5, autonomous: 1, autonomous_cascade: 1}
start: a
subtasks: {P1: detect, P6: cover}
nodes:
  a: {subtask: P1, manual: {cost: 6, next: [{to: b, p: 1}]},
      autonomous: {cost: 2, next: [{to: b, p: 0.8}], failure_cost: 10},
      autonomous_cascade: {cost: 3, next: [{to: b, p: 0.9}], failure_cost: 10}}
  b: {subtask: P6, manual: {cost: 4, next: [{to: g, p: 1}]}, assisted: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_a_file_declares_modes_with_degrees_in_tie_order():
    task = loads_task(GRADED)
    assert dict(task.modes) == {"manual": 0.0, "assisted": 0.5, "autonomous": 1.0, "autonomous_cascade": 1.0}
    assert list(task.modes) == ["manual", "assisted", "autonomous", "autonomous_cascade"]
    assert task.multimode
    assert list(task.nodes["a"].modes) == ["manual", "autonomous", "autonomous_cascade"]  # as the node writes them
    assert dict(choices(task)) == {"P1": ("manual", "autonomous", "autonomous_cascade"), "P6": ("manual", "assisted")}
    # --autonomous switches P1 (manual <-> autonomous) and P6 (manual <-> assisted, the nearest to 1)
    assert task.switchable == ("P1", "P6")


def test_without_modes_the_default_is_manual_and_autonomous():
    task = vaplan.testing.toy_task()
    assert dict(task.modes) == dict(DEFAULT_MODES) == {"manual": 0.0, "autonomous": 1.0}
    assert not task.multimode
    assert "modes" not in task_to_dict(task)


def test_modes_and_contexts_survive_writing_reading_and_pickling():
    text = GRADED + "contexts:\n  dim: {p: 0.25, changes: {'nodes.a.autonomous.next[0].p': 0.5}}\n  bright: {p: 0.75}\n"
    task = loads_task(text)
    for again in (loads_task(dump_task(task)), loads_task(dump_task(task, fmt="json"), fmt="json"),
                  pickle.loads(pickle.dumps(task))):
        assert again == task
        assert dict(again.modes) == dict(task.modes)
        assert again.contexts == task.contexts


BAD = [  # (edit of GRADED, the error's key path and words)
    (("assisted: {cost: 2", "asisted: {cost: 2"),
     "nodes.b.asisted: undeclared mode (modes: manual, assisted, autonomous, autonomous_cascade); "
     "did you mean 'assisted'?"),
    (("autonomous: 1,", "autonomous: 1.5,"), "modes.autonomous: must be in [0, 1], got 1.5"),
    (("autonomous: 1,", "autonomous: -0.1,"), "modes.autonomous: must be in [0, 1], got -0.1"),
    (("assisted: 0.5,", "assisted: 0.5, subtask: 0.7,"), "modes.subtask: 'subtask' is a node keyword, not a mode name"),
    (("assisted: 0.5,", "assisted: 0.5, 2fast: 0.7,"), "modes.2fast: a mode name must be an identifier"),
    (("modes: {manual: 0, assisted: 0.5, autonomous: 1, autonomous_cascade: 1}", "modes: {}"),
     "modes: must declare at least one mode"),
    (("assisted: 0.5,", "assisted: high,"), "modes.assisted: must be a number"),
]


@pytest.mark.parametrize("edit, message", BAD, ids=[b[1].split(":")[0] + "-" + str(i) for i, b in enumerate(BAD)])
def test_a_bad_modes_file_is_one_line_naming_the_file_and_the_key_path(tmp_path, capsys, edit, message):
    old, new = edit
    assert old in GRADED
    f = tmp_path / "bad.yaml"
    f.write_text(GRADED.replace(old, new, 1))
    with pytest.raises(TaskFormatError) as err:
        vaplan.load_task(f)
    assert str(err.value).startswith(f"{f}: {message}"), str(err.value)
    from vaplan.cli import main

    assert main(["check", str(f)]) == 2
    out = capsys.readouterr()
    assert message in out.err and len(out.err.strip().splitlines()) == 1


def test_a_two_mode_file_with_a_mode_key_it_does_not_know_still_says_unknown_key():
    text = vaplan.testing.TOY_TASKS["pick"].replace("manual:", "manul:", 1)
    with pytest.raises(TaskFormatError, match="unknown key; did you mean 'manual'"):
        loads_task(text)


CONTEXTS_BAD = [
    ("  dim: {p: 0.25, changes: {'nodes.a.autonomous.next[0].p': 0.5}}\n  bright: {p: 0.7}\n",
     "contexts: the contexts' p sum to 0.95, not 1"),
    ("  dim: {p: 0.25, changes: {'nodes.a.autonomos.next[0].p': 0.5}}\n  bright: {p: 0.75}\n",
     "contexts.dim.changes.nodes.a.autonomos.next[0].p: no such node or mode; "
     "did you mean 'nodes.a.autonomous.next[0].p'?"),
    ("  dim: {p: 0.25, changes: {'nodes.a.autonomous.next[0].p': 1.5}}\n  bright: {p: 0.75}\n",
     "contexts.dim.changes.nodes.a.autonomous.next[0].p: must be in (0, 1], got 1.5"),
    ("  dim: {p: 0.25, chnges: {}}\n  bright: {p: 0.75}\n", "contexts.dim.chnges: unknown key; did you mean 'changes'?"),
    ("  dim: {changes: {}}\n  bright: {p: 1}\n", "contexts.dim.p: required key is missing"),
]


@pytest.mark.parametrize("body, message", CONTEXTS_BAD, ids=range(len(CONTEXTS_BAD)))
def test_bad_contexts_are_refused_at_their_key_path(tmp_path, body, message):
    f = tmp_path / "bad.yaml"
    f.write_text(GRADED + "contexts:\n" + body)
    with pytest.raises(TaskFormatError) as err:
        vaplan.load_task(f)
    assert str(err.value) == f"{f}: {message}"


def test_the_schema_describes_modes_and_contexts():
    jsonschema = pytest.importorskip("jsonschema")
    v = jsonschema.Draft202012Validator(json_schema())
    doc = task_to_dict(loads_task(GRADED + "contexts:\n  all: {p: 1}\n"))
    assert list(v.iter_errors(json.loads(json.dumps(doc)))) == []
    doc["modes"]["goal"] = 0.3
    assert list(v.iter_errors(doc))
    bad = task_to_dict(loads_task(GRADED))
    bad["nodes"]["b"]["assisted"]["cost"] = -1  # a declared mode is a mode: checked as one
    assert list(v.iter_errors(bad))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(modes_tasks(loop_prob=0.2))
def test_random_modes_files_read_back_as_themselves(task):
    again = parse_task(json.loads(json.dumps(task_to_dict(task))), source=task.source, warn=False)
    assert again == task


def test_a_big_json_modes_file_takes_the_validating_reader(tmp_path):
    """The fast JSON reader knows only autonomous and manual: a file with modes of its own falls back
    to the validating reader and reads the same."""
    from vaplan.model import _fast

    doc = random_modes_dict(1, n_nodes=6)
    small = parse_task(doc, warn=False)
    doc["x-padding"] = "x" * _fast.MIN_BYTES
    f = tmp_path / "big.json"
    f.write_text(json.dumps(doc))
    big = vaplan.load_task(f, warn=False)
    assert dict(big.modes) == dict(small.modes) and big.nodes == small.nodes
