"""The PRISM export follows the engine's one group rule (``vaplan.engine.chosen_groups``)."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import HealthCheck, given, settings

import vaplan
from support.storm import storm_value
from vaplan.engine import chosen_groups
from vaplan.export import prism_property, to_prism
from vaplan.testing import random_task_dict, tasks

ACTION = re.compile(r"^  \[n(\d+)g(\d+)\] s=\d+ -> .*;( // followed)?$")


def _plans(task):
    return [(), tuple(task.switchable)]


def _used(task, auto):
    """(node index, node id, mode name, mode) of every node's mode under the plan."""
    out = []
    for i, (nid, node) in enumerate(task.nodes.items()):
        mode = node.mode_for(node.subtask in auto)
        if mode is not None:
            out.append((i, nid, next(k for k, m in node.modes.items() if m is mode), mode))
    return out


def _actions(text):
    """node index -> [(group index, marked followed)] of the exported actions."""
    acts: dict[int, list[tuple[int, bool]]] = {}
    for line in text.splitlines():
        m = ACTION.match(line)
        if m:
            acts.setdefault(int(m[1]), []).append((int(m[2]), m[3] is not None))
    return acts


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tasks(max_nodes=8, max_subtasks=3, group_prob=0.6, loop_prob=0.3))
def test_the_followed_group_is_the_engines(task):
    for auto in _plans(task):
        want = chosen_groups(task, auto)
        every = _actions(to_prism(task, auto))
        only = _actions(text := to_prism(task, auto, groups="followed"))
        assert text.splitlines()[3] == "dtmc"
        assert prism_property(task, auto, groups="followed") == 'R{"cost"}=? [ F "done" ]'
        for i, nid, name, mode in _used(task, auto):
            g = want.get((nid, name), 0)
            assert only[i] == [(g, False)]
            if len(mode.groups) > 1:
                assert every[i] == [(k, k == g) for k in range(len(mode.groups))]
            else:
                assert every[i] == [(0, False)]


def test_groups_is_checked():
    task = vaplan.parse_task(random_task_dict(1, n_nodes=5, n_subtasks=2), warn=False)
    with pytest.raises(vaplan.InputError, match=r"^groups must be one of 'all', 'followed', got 'best'$"):
        to_prism(task, groups="best")


def _close(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


@pytest.mark.parametrize("seed", range(8))
def test_storm_on_the_followed_groups_gives_the_engines_cost_and_success(seed, tmp_path):
    """Models I/II: the MDP's minimum and the followed DTMC's cost are E(start); the DTMC's P(goal)
    is the engine's success probability (the MDP has no single one)."""
    loops = 0.4 if seed % 2 else 0.0
    task = vaplan.parse_task(random_task_dict(seed, n_nodes=9, n_subtasks=3, group_prob=0.6, loop_prob=loops),
                             warn=False)
    for auto in _plans(task):
        res = vaplan.expected_cost(task, auto)
        mdp = storm_value(task, auto, prism_property(task, auto), tmp_path)
        assert _close(res.expected_cost, mdp), (auto, res.expected_cost, mdp)
        e = storm_value(task, auto, 'R{"cost"}=? [ F "done" ]', tmp_path, groups="followed")
        p = storm_value(task, auto, 'P=? [ F "goal" ]', tmp_path, groups="followed")
        assert _close(res.expected_cost, e), (auto, res.expected_cost, e)
        assert _close(res.success_probability, p), (auto, res.success_probability, p)
