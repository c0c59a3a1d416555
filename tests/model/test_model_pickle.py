"""A task pickles as its arrays (vaplan.model._arrays.reduce_task) and unpickles as an equal task."""

from __future__ import annotations

import json
import pickle
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vaplan
from vaplan.engine import compile_task, expected_cost
from vaplan.model import _fast, parse_task
from vaplan.model._arrays import LazyNodes
from vaplan.testing import random_task_dict

_FIELDS = ("mode_auto", "mode_man", "switch", "mode_cost", "mode_g0", "group_const", "group_o0", "out_to", "out_p",
           "fail_out")


def _annotate(doc: dict, seed: int) -> dict:
    """``doc`` with annotations on the task, some nodes, modes and outcomes (as a fitted task has)."""
    rng = np.random.default_rng(seed)
    doc["x-origin"] = {"fitted": True}
    for nid, node in doc["nodes"].items():
        if rng.random() < 0.3:
            node["x-note"] = f"note of {nid}"
        for name in ("autonomous", "manual", "fixed"):
            mode = node.get(name)
            if mode is None:
                continue
            if rng.random() < 0.5:
                mode["n"] = int(rng.integers(1, 50))
            for o in mode.get("next", []):
                if rng.random() < 0.5 and 0 < o["p"] < 1:
                    o["p_ci"] = [o["p"] / 2, (1 + o["p"]) / 2]
    return doc


def _same(a, b) -> None:
    assert b == a
    assert list(b.nodes) == list(a.nodes) and dict(b.subtasks) == dict(a.subtasks)
    assert (b.name, b.start, b.units, b.source) == (a.name, a.start, a.units, a.source)
    assert dict(b.annotations) == dict(a.annotations)
    for nid, node in a.nodes.items():
        other = b.nodes[nid]
        assert dict(other.annotations) == dict(node.annotations)
        for name, m in node.modes.items():
            om = other.modes[name]
            assert dict(om.annotations) == dict(m.annotations)
            for g, og in zip(m.groups, om.groups, strict=True):
                assert dict(og.annotations) == dict(g.annotations)
                for o, oo in zip(g.outcomes, og.outcomes, strict=True):
                    assert dict(oo.annotations) == dict(o.annotations)
    ca, cb = compile_task(a), compile_task(b)
    assert ca.ids == cb.ids and ca.start == cb.start and ca.cyclic == cb.cyclic
    for f in _FIELDS:
        x, y = getattr(ca, f), getattr(cb, f)
        assert x.dtype == y.dtype and np.array_equal(x, y), f


def _has_loops(task):
    """A loop in the graph, or a failure that goes on somewhere (the loop solver's case)."""
    return task.cyclic or task.continues_after_failure


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 12), k=st.integers(1, 4),
       group_prob=st.sampled_from([0.0, 0.3]), loop_prob=st.sampled_from([0.0, 0.3]), notes=st.booleans())
def test_a_parsed_task_unpickles_equal(seed, n, k, group_prob, loop_prob, notes):
    doc = random_task_dict(seed, n_nodes=n, n_subtasks=k, group_prob=group_prob, loop_prob=loop_prob)
    if notes:
        doc = _annotate(doc, seed)
    task = parse_task(doc, source="t.yaml", warn=False)
    back = pickle.loads(pickle.dumps(task))
    assert isinstance(back.nodes, LazyNodes)
    _same(task, back)
    assert _has_loops(back) == _has_loops(parse_task(doc, warn=False))
    for plan in ([], list(task.switchable)):
        x, y = expected_cost(task, plan), expected_cost(back, plan)
        assert x.expected_cost == y.expected_cost and x.nodes == y.nodes
    # pickled again from the arrays it was unpickled into: the same bytes
    assert pickle.dumps(back) == pickle.dumps(pickle.loads(pickle.dumps(back)))


def test_the_fast_readers_task_unpickles_equal(tmp_path, monkeypatch):
    monkeypatch.setattr(_fast, "MIN_BYTES", 0)
    doc = random_task_dict(3, n_nodes=30, n_subtasks=4, group_prob=0.3, loop_prob=0.2)
    src = tmp_path / "t.json"
    src.write_text(json.dumps(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        task = vaplan.load_task(src)
    assert isinstance(task.nodes, LazyNodes)
    back = pickle.loads(pickle.dumps(task))
    _same(task, back)
    assert _has_loops(back) and _has_loops(task)


@pytest.mark.parametrize("loop_prob", [0.0, 0.3])
def test_has_loops_of_the_arrays_matches_the_walk_over_the_nodes(loop_prob):
    for seed in range(30):
        doc = random_task_dict(seed, n_nodes=10, n_subtasks=3, loop_prob=loop_prob)
        task = parse_task(doc, warn=False)
        walked = _has_loops(task)  # the parsed task: its walk over the nodes
        assert _has_loops(pickle.loads(pickle.dumps(task))) == walked  # the arrays' answer


def test_unpickling_checks_the_numbers():
    task = parse_task(random_task_dict(1, n_nodes=6, n_subtasks=2), warn=False)
    fn, args = task.__reduce__()
    args[0].out_p[0] = 2.0
    with pytest.raises(ValueError, match="not valid"):
        fn(*args)
