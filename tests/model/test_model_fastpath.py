"""The fast JSON reader (vaplan.model._fast) agrees with the stdlib reader + validator on every input.

For valid plain documents it must build the same task (nodes, subtasks, topological order, compiled
arrays bit for bit, expected costs, warnings); for everything else it must step aside so the slow
path's error message comes out unchanged.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.engine import compile_task, expected_cost
from vaplan.errors import TaskFormatError
from vaplan.model import _fast, lint, validate
from vaplan.model._fast import LazyNodes, fast_load_json
from vaplan.model._read import parse_json
from vaplan.testing import random_task_dict

GOOD_DOC = {
    "name": "t", "start": "s", "subtasks": {"A": "first", "B": "second"},
    "nodes": {
        "s": {"fixed": {"next": [{"to": "a", "p": 1}]}},
        "a": {"subtask": "A", "autonomous": {"cost": 2, "next": [{"to": "b", "p": 0.9}], "failure_cost": 10},
              "manual": {"cost": 5, "next": [{"to": "b", "p": 1}]}},
        "b": {"subtask": "B", "autonomous": {"cost": 1, "groups": [{"next": [{"to": "g", "p": 0.5}], "failure_cost": 3}]},
              "manual": {"cost": 3, "next": [{"to": "g", "p": 1}]}},
        "g": {"goal": True},
    },
}
GOOD = json.dumps(GOOD_DOC)


@pytest.fixture(autouse=True)
def _fast_for_small_files(monkeypatch):
    """Small documents normally skip the fast reader; these tests want it for every size."""
    monkeypatch.setattr(_fast, "MIN_BYTES", 0)


def _edit(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


# the YAML cases of test_model_errors.py, written in JSON: (case, text, place, message fragment)
BAD = [
    ("duplicate-key", _edit('"g": {"goal": true}', '"g": {"goal": true}, "g": {"goal": true}'), "nodes.g", "duplicate key"),
    ("duplicate-top-key", _edit('"name": "t"', '"name": "t", "name": "u"'), "name", "duplicate key"),
    ("duplicate-outcome-key", _edit('{"to": "b", "p": 0.9}', '{"to": "b", "p": 0.9, "p": 0.8}'), "next[0].p", "duplicate key"),
    ("duplicate-subtask", _edit('"B": "second"', '"B": "second", "A": "again"'), "subtasks.A", "duplicate key"),
    ("unknown-key", _edit('"cost": 2,', '"cots": 2,'), "nodes.a.autonomous.cots", "did you mean 'cost'"),
    ("unknown-top-key", _edit('"name": "t"', '"name": "t", "nmae": "x"'), "nmae", "did you mean 'name'"),
    ("wrong-type-cost", _edit('"cost": 2,', '"cost": "two",'), "nodes.a.autonomous.cost", "must be a number"),
    ("string-number", _edit('"cost": 2,', '"cost": "2",'), "nodes.a.autonomous.cost", "must be a number"),
    ("bool-cost", _edit('"cost": 2,', '"cost": true,'), "nodes.a.autonomous.cost", "must be a number"),
    ("bool-id", _edit('"subtask": "A"', '"subtask": true'), "nodes.a.subtask", "must not be a boolean"),
    ("null-id", _edit('"start": "s"', '"start": null'), "start", "must not be a null"),
    ("empty-id", _edit('"start": "s"', '"start": ""'), "start", "must not be empty"),
    ("nan", _edit('"cost": 2,', '"cost": NaN,'), "nodes.a.autonomous.cost", "finite"),
    ("inf", _edit('"cost": 2,', '"cost": Infinity,'), "nodes.a.autonomous.cost", "finite"),
    ("huge", _edit('"cost": 2,', '"cost": 1e400,'), "nodes.a.autonomous.cost", "finite"),
    ("negative-cost", _edit('"cost": 2,', '"cost": -2,'), "nodes.a.autonomous.cost", "must be >= 0"),
    ("negative-outcome-cost", _edit('{"to": "b", "p": 0.9}', '{"to": "b", "p": 0.9, "cost": -1e-300}'), "next[0].cost", ">= 0"),
    ("negative-failure-cost", _edit('"failure_cost": 10', '"failure_cost": -1'), "nodes.a.autonomous.failure_cost", ">= 0"),
    ("negative-group-failure-cost", _edit('"failure_cost": 3', '"failure_cost": -3'), "groups[0].failure_cost", ">= 0"),
    ("p-zero", _edit('"p": 0.9', '"p": 0'), "nodes.a.autonomous.next[0].p", "(0, 1]"),
    ("p-negative-zero", _edit('"p": 0.9', '"p": -0.0'), "nodes.a.autonomous.next[0].p", "(0, 1]"),
    ("p-over-one", _edit('"p": 0.9', '"p": 1.2'), "nodes.a.autonomous.next[0].p", "(0, 1]"),
    ("p-just-over-one", _edit('"p": 0.9', '"p": 1.0000000000000002'), "nodes.a.autonomous.next[0].p", "(0, 1]"),
    ("group-sum", _edit('[{"to": "b", "p": 0.9}]', '[{"to": "b", "p": 0.6}, {"to": "g", "p": 0.5}]'), "nodes.a.autonomous.next", "sum to 1.1"),
    ("group-sum-grouped", _edit('[{"to": "g", "p": 0.5}]', '[{"to": "g", "p": 0.5}, {"to": "g", "p": 0.500000002}]'), "groups[0].next", "over 1"),
    ("unknown-node", _edit('"to": "b", "p": 0.9', '"to": "bb", "p": 0.9'), "nodes.a.autonomous.next[0].to", "unknown node 'bb'"),
    ("unknown-subtask", _edit('"subtask": "A"', '"subtask": "Q"'), "nodes.a.subtask", "unknown subtask 'Q'"),
    ("goal-not-true", _edit('"goal": true', '"goal": false'), "nodes.g.goal", "must be true"),
    ("goal-one", _edit('"goal": true', '"goal": 1'), "nodes.g.goal", "must be true"),
    ("goal-mixed", _edit('"g": {"goal": true}', '"g": {"goal": true, "subtask": "A"}'), "nodes.g", "must not also have subtask"),
    ("fixed-mixed", _edit('"s": {"fixed": {"next": [{"to": "a", "p": 1}]}}', '"s": {"fixed": {"next": [{"to": "a", "p": 1}]}, "subtask": "A"}'), "nodes.s", "must not also have"),
    ("empty-node", _edit('"g": {"goal": true}', '"g": {}'), "nodes.g", "a node must be a goal"),
    ("no-subtask", _edit('"subtask": "A", ', ''), "nodes.a.subtask", "required key is missing"),
    ("empty-groups", _edit('"groups": [{"next": [{"to": "g", "p": 0.5}], "failure_cost": 3}]', '"groups": []'), "nodes.b.autonomous.groups", "must not be empty"),
    ("group-without-next", _edit('{"next": [{"to": "g", "p": 0.5}], "failure_cost": 3}', '{"failure_cost": 3}'), "groups[0].next", "required key is missing"),
    ("failure-cost-beside-groups", _edit('"cost": 1, "groups":', '"cost": 1, "failure_cost": 2, "groups":'), "nodes.b.autonomous.failure_cost", "beside groups"),
    ("next-and-groups", _edit('"manual": {"cost": 3, "next": [{"to": "g", "p": 1}]}', '"manual": {"cost": 3, "next": [{"to": "g", "p": 1}], "groups": [{"next": []}]}'), "nodes.b.manual", "exactly one of next, groups"),
    ("no-next", _edit('"manual": {"cost": 5, "next": [{"to": "b", "p": 1}]}', '"manual": {"cost": 5}'), "nodes.a.manual", "exactly one of next, groups"),
    ("outcome-without-p", _edit('{"to": "b", "p": 0.9}', '{"to": "b"}'), "next[0].p", "required key is missing"),
    ("no-modes", _edit(', "autonomous": {"cost": 1, "groups": [{"next": [{"to": "g", "p": 0.5}], "failure_cost": 3}]}, "manual": {"cost": 3, "next": [{"to": "g", "p": 1}]}', ''), "nodes.b", "at least one of autonomous, manual"),
    ("start-not-node", _edit('"start": "s"', '"start": "x"'), "start", "'x' is not a node"),
    ("failure-to-unknown", _edit('"failure_cost": 10', '"failure_cost": 10, "failure_to": "aa"'), "nodes.a.autonomous.failure_to", "unknown node 'aa'"),
    ("missing-name", _edit('"name": "t", ', ''), "name", "required"),
    ("missing-nodes-empty", _edit(GOOD[GOOD.index('"nodes"'):-1], '"nodes": {}'), "nodes", "at least one node"),
    ("bad-format", '{"format": "vaplan/2", ' + GOOD[1:], "format", "must be 'vaplan/1'"),
    ("format-number", '{"format": 1, ' + GOOD[1:], "format", "must be 'vaplan/1'"),
    ("name-number", _edit('"name": "t"', '"name": 5'), "name", "must be a string"),
    ("units-number", _edit('"name": "t"', '"name": "t", "units": 5'), "units", "must be a string"),
    ("subtask-desc-number", _edit('"first"', '7'), "subtasks.A", "must be a string"),
    ("not-a-mapping", '["a", "b"]', "", "must be a mapping"),
    ("null-document", 'null', "", "empty document"),
    ("json-syntax", GOOD[:-1], "line", "invalid JSON"),
    ("trailing-data", GOOD + " {}", "line", "invalid JSON"),
    ("control-char", _edit('"first"', '"fir\tst"'), "line", "invalid JSON"),
]

# valid documents the fast reader leaves to the slow path (or takes): the result must be the same
VALID = [
    ("plain", GOOD),
    ("loop", _edit('"manual": {"cost": 3, "next": [{"to": "g", "p": 1}]}', '"manual": {"cost": 3, "next": [{"to": "a", "p": 1}]}')),
    ("self-loop", _edit('"manual": {"cost": 3, "next": [{"to": "g", "p": 1}]}', '"manual": {"cost": 3, "next": [{"to": "b", "p": 0.5}, {"to": "g", "p": 0.5}]}')),
    ("failure-to", _edit('"failure_cost": 10', '"failure_cost": 10, "failure_to": "s"')),
    ("failure-to-in-groups", _edit('"failure_cost": 3}', '"failure_to": "b", "failure_cost": 3}')),
    ("restart-fixed", _edit('"s": {"fixed": {"next": [{"to": "a", "p": 1}]}}',
                            '"s": {"fixed": {"failure_to": "g", "next": [{"to": "a", "p": 0.5}]}}')),
    ("annotations", _edit('"cost": 2,', '"cost": 2, "n": 12, "cost_ci": [1.5, 2.5], "x-lab": {"rig": 3},')),
    ("note-on-task", _edit('"name": "t"', '"name": "t", "note": "hello", "x-k": [1]')),
    ("escaped-id", _edit('"to": "b", "p": 0.9', '"to": "\\u0062", "p": 0.9')),
    ("unicode-id", GOOD.replace('"a"', '"\\u00e4"').replace('"to": "a"', '"to": "\\u00e4"')),
    ("raw-utf8-desc", _edit('"first"', '"erst\u00e9"')),
    ("manual-first", _edit('"autonomous": {"cost": 2, "next": [{"to": "b", "p": 0.9}], "failure_cost": 10}, "manual": {"cost": 5, "next": [{"to": "b", "p": 1}]}',
                           '"manual": {"cost": 5, "next": [{"to": "b", "p": 1}]}, "autonomous": {"cost": 2, "next": [{"to": "b", "p": 0.9}], "failure_cost": 10}')),
    ("int-subtask-id", GOOD.replace('"A"', '"7"').replace('"subtask": "7"', '"subtask": 7')),
    ("null-units-and-desc", _edit('"name": "t"', '"name": "t", "units": null').replace('"first"', 'null')),
    ("units", _edit('"name": "t"', '"format": "vaplan/1", "name": "t", "units": "s"')),
    ("numbers", _edit('"cost": 2,', '"cost": 2.50E+1,').replace('"cost": 5', '"cost": 0.000123456789012345678901')
     .replace('"p": 0.9', '"p": 9e-1').replace('"cost": 3', '"cost": 123456789012345678901234567890')),
    ("negative-zero", _edit('"cost": 2,', '"cost": -0,').replace('"cost": 5', '"cost": -0.0')),
    ("empty-next", _edit('"next": [{"to": "a", "p": 1}]', '"next": []')),
    ("outcome-cost-first", _edit('{"to": "b", "p": 0.9}', '{"cost": 1.5, "p": 0.9, "to": "b"}')),
    ("whitespace", GOOD.replace(", ", ",\n\t ").replace(": ", " :\r\n")),
    ("bom", "\ufeff" + GOOD),
    ("group-sum-within-tolerance", _edit('[{"to": "g", "p": 0.5}]', '[{"to": "g", "p": 0.5}, {"to": "g", "p": 0.5000000005}]')),
    ("unreachable-and-unused", _edit('"B": "second"', '"B": "second", "C": "unused"').replace('"g": {"goal": true}', '"g": {"goal": true}, "orphan": {"goal": true}, "o2": {"fixed": {"next": [{"to": "orphan", "p": 0.5}]}}')),
]


def _slow(text: str, source: str):
    """The stdlib reader + validator: (task, warnings) or the error message."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        try:
            if text.startswith("\ufeff"):
                text = text[1:]  # what read_document's utf-8-sig decoding does
            task = validate(parse_json(text, source), source=source)
        except TaskFormatError as exc:
            return str(exc), []
    return task, [str(w.message) for w in rec]


def _fast_file(path):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        try:
            task = vaplan.load_task(path)
        except TaskFormatError as exc:
            return str(exc), []
    return task, [str(w.message) for w in rec]


def _same_compiled(a, b) -> None:
    ca, cb = compile_task(a), compile_task(b)
    assert ca.ids == cb.ids and ca.index == cb.index and ca.start == cb.start and ca.switchable == cb.switchable
    for f in ("mode_auto", "mode_man", "switch", "mode_cost", "mode_g0", "group_const", "group_o0", "out_to", "out_p",
              "fail_out"):
        x, y = getattr(ca, f), getattr(cb, f)
        assert x.dtype == y.dtype and np.array_equal(x, y), f
    assert ca.cyclic == cb.cyclic


def _same_task(fast, slow) -> None:
    assert fast == slow
    assert dict(fast.nodes) == dict(slow.nodes)
    assert list(fast.nodes) == list(slow.nodes)
    assert dict(fast.subtasks) == dict(slow.subtasks) and list(fast.subtasks) == list(slow.subtasks)
    assert (fast.name, fast.start, fast.units, fast.source) == (slow.name, slow.start, slow.units, slow.source)
    assert dict(fast.annotations) == dict(slow.annotations)
    assert fast.switchable == slow.switchable
    assert dict(fast.fixed_subtasks) == dict(slow.fixed_subtasks)
    assert dict(fast.nodes_of) == dict(slow.nodes_of)
    assert fast.topological_order == slow.topological_order
    assert fast.cyclic == slow.cyclic
    assert fast.reachable() == slow.reachable()
    assert list(fast.parameters()) == list(slow.parameters())
    _same_compiled(fast, slow)


@pytest.mark.parametrize("case,text,place,fragment", BAD, ids=[b[0] for b in BAD])
def test_bad_json_gives_the_slow_paths_message(tmp_path, case, text, place, fragment):
    path = tmp_path / f"{case}.json"
    path.write_text(text, encoding="utf-8")
    msg, _ = _slow(text, str(path))
    assert isinstance(msg, str), f"{case}: the slow path accepted it"
    assert place in msg and fragment in msg, msg
    assert fast_load_json(text.encode(), source=str(path)) is None  # the fast reader steps aside
    got, _ = _fast_file(path)
    assert got == msg
    with pytest.raises(TaskFormatError) as exc:
        vaplan.loads_task(text, source=str(path), fmt="json")
    assert str(exc.value) == msg


@pytest.mark.parametrize("case,text", VALID, ids=[v[0] for v in VALID])
def test_valid_json_gives_the_slow_paths_task(tmp_path, case, text):
    path = tmp_path / f"{case}.json"
    path.write_text(text, encoding="utf-8")
    slow, slow_warn = _slow(text, str(path))
    assert not isinstance(slow, str), slow
    fast, fast_warn = _fast_file(path)
    _same_task(fast, slow)
    assert fast_warn == slow_warn
    for autonomous in ([], list(slow.switchable)):
        assert expected_cost(fast, autonomous).expected_cost == expected_cost(slow, autonomous).expected_cost
    if case in ("plain", "loop", "self-loop", "failure-to", "manual-first", "units", "numbers", "negative-zero",
                "empty-next", "whitespace", "bom", "null-units-and-desc", "outcome-cost-first",
                "group-sum-within-tolerance", "unreachable-and-unused", "failure-to-in-groups", "restart-fixed"):
        assert isinstance(fast.nodes, LazyNodes), "the fast reader should take this document"
    if case == "unreachable-and-unused":
        assert any("unreachable from start: orphan, o2" in w for w in fast_warn)
        assert any("not used by any node: C" in w for w in fast_warn)


def test_lazy_nodes_are_a_read_only_mapping(tmp_path):
    path = tmp_path / "t.json"
    path.write_text(GOOD)
    task = vaplan.load_task(path)
    nodes = task.nodes
    assert isinstance(nodes, LazyNodes)
    assert len(nodes) == 4 and list(nodes) == ["s", "a", "b", "g"] and "a" in nodes and "zz" not in nodes
    assert nodes["a"] is nodes["a"]
    assert nodes.get("zz") is None
    with pytest.raises(KeyError):
        nodes["zz"]
    with pytest.raises(TypeError):
        nodes["a"] = None
    a = nodes["a"]
    assert a.kind == "assignable" and a.subtask == "A" and a.switchable
    assert a.modes["autonomous"].groups[0].failure_cost == 10.0
    assert nodes["b"].modes["autonomous"].grouped and not nodes["b"].modes["manual"].grouped
    # with_values leaves the fast form behind and still checks ranges
    t2 = task.with_values({"nodes.a.autonomous.cost": 4.0})
    assert t2.nodes["a"].modes["autonomous"].cost == 4.0
    assert expected_cost(t2, ["A"]).expected_cost > expected_cost(task, ["A"]).expected_cost


def _plans(task, rng):
    k = len(task.switchable)
    yield []
    yield list(task.switchable)
    for _ in range(3):
        yield [s for s, on in zip(task.switchable, rng.integers(0, 2, size=k), strict=True) if on]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 14), k=st.integers(1, 5),
       group_prob=st.sampled_from([0.0, 0.3]), indent=st.sampled_from([None, 1]),
       loop_prob=st.sampled_from([0.0, 0.2, 0.6]))
def test_random_tasks_fast_equals_slow(tmp_path, seed, n, k, group_prob, indent, loop_prob):
    doc = random_task_dict(seed, n_nodes=n, n_subtasks=k, group_prob=group_prob, loop_prob=loop_prob)
    text = json.dumps(doc, indent=indent)
    path = tmp_path / "r.json"
    path.write_text(text)
    slow, slow_warn = _slow(text, str(path))
    fast, fast_warn = _fast_file(path)
    assert isinstance(fast.nodes, LazyNodes)
    # what `vaplan check` asks comes from the arrays, without building the lazy nodes
    assert lint(fast) == lint(slow)
    assert fast.goals == slow.goals
    assert fast.cached("n_outcomes") == sum(len(g.outcomes) for nd in slow.nodes.values() for m in nd.modes.values()
                                            for g in m.groups)
    assert list(fast.cached("repeated")) == [s for s in slow.switchable
                                             if sum(slow.nodes[n].switchable for n in slow.nodes_of[s]) > 1]
    assert repr(fast.nodes).endswith(", 0 built>")
    _same_task(fast, slow)
    assert fast_warn == slow_warn
    rng = np.random.default_rng(seed)
    for plan in _plans(slow, rng):
        a, b = expected_cost(fast, plan), expected_cost(slow, plan)
        assert a.expected_cost == b.expected_cost and a.nodes == b.nodes
    # the fast reader's total cost comes from its arrays, without building the lazy nodes
    assert fast.total_cost == pytest.approx(slow.total_cost, rel=1e-12, abs=1e-12)


_LITERAL = st.one_of(
    st.integers(0, 10**30).map(str),
    st.floats(min_value=0, allow_nan=False, allow_infinity=False).map(repr),
    st.tuples(st.floats(min_value=0, max_value=1e6, allow_nan=False), st.integers(0, 25)).map(lambda t: f"{t[0]:.{t[1]}f}"),
    st.tuples(st.floats(min_value=0, max_value=1e300, allow_nan=False), st.integers(0, 20),
              st.sampled_from("eE")).map(lambda t: f"{t[0]:.{t[1]}e}".replace("e", t[2])),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cost=_LITERAL, p=st.floats(min_value=1e-300, max_value=1.0).map(repr))
def test_numbers_read_exactly_as_float_does(cost, p):
    text = _edit('"cost": 2,', f'"cost": {cost},').replace('"p": 0.9', f'"p": {p}')
    task = fast_load_json(text.encode(), source="<t>", warn=False)
    assert task is not None
    m = task.nodes["a"].modes["autonomous"]
    assert m.cost == float(cost) and m.groups[0].outcomes[0].p == float(p)
    assert m == validate(parse_json(text, "<t>"), source="<t>", warn=False).nodes["a"].modes["autonomous"]


def test_small_files_take_the_stdlib_reader(tmp_path, monkeypatch):
    monkeypatch.setattr(_fast, "MIN_BYTES", 1 << 20)
    path = tmp_path / "t.json"
    path.write_text(GOOD)
    assert not isinstance(vaplan.load_task(path).nodes, LazyNodes)
    monkeypatch.setattr(_fast, "MIN_BYTES", len(GOOD))
    assert isinstance(vaplan.load_task(path).nodes, LazyNodes)
    assert isinstance(vaplan.loads_task(GOOD, fmt="json").nodes, LazyNodes)


def test_costs_adding_up_past_the_largest_float_are_refused_on_the_fast_path(tmp_path):
    doc = json.loads(GOOD)
    doc["nodes"]["a"]["manual"]["cost"] = 1e308
    doc["nodes"]["b"]["manual"]["cost"] = 1e308
    text = json.dumps(doc) + " " * _fast.MIN_BYTES  # large enough for the compiled reader
    path = tmp_path / "big.json"
    path.write_text(text)
    fast = fast_load_json(path.read_bytes(), source=str(path), warn=False)
    assert fast is not None and fast.total_cost == float("inf")  # the compiled reader took it
    with pytest.raises(TaskFormatError, match="add up past the largest float"):
        vaplan.load_task(path)


@pytest.mark.parametrize("literal", ["9" * 400, "-" + "9" * 400, "9" * 5000, "1e400"])
def test_numbers_past_the_float_range_in_a_large_file_are_one_line(tmp_path, capsys, literal):
    from vaplan.cli import main

    text = GOOD.replace('"cost": 5', f'"cost": {literal}', 1)
    assert text != GOOD
    path = tmp_path / "big.json"
    path.write_text(text + " " * _fast.MIN_BYTES)  # past the size where the fast reader is tried
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and f"{path}: nodes.a.manual.cost: must be a finite number, got " in err[0], err
    assert len(err[0]) < 300
