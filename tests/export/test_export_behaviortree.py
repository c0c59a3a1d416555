"""The exported trees run the plan that was priced: ticked with modules that succeed with their
outcome probability, BehaviorTree.CPP (behaviortreepy) and py_trees trees reach the goal as often,
and cost as much on average, as the engine says of that plan (P(goal), E(start)).

The tasks have one outcome per group (a tree cannot see which of several outcomes a module
reached) and every kind of failure a tree can hold: an abort (no ``failure_to``), a retry of the
node itself and a restart from the start node. A tree that tried the operator after an autonomous
failure, or restarted an abort, would reach the goal more often than the plan says.
"""

from __future__ import annotations

import itertools
import math
import random
from xml.etree import ElementTree as ET

import pytest

import vaplan
from support import require_module
from vaplan.export.behaviortree import bt_id, to_behaviortree_xml
from vaplan.testing import TOY_TASKS

TUTORIAL = TOY_TASKS["pick"]  # the README tutorial: every failure restarts

MIXED = """
name: mixed
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.7}], failure_cost: 1, failure_to: a},
      manual: {cost: 4, next: [{to: b, p: 0.95}], failure_cost: 2}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.6}], failure_cost: 4, failure_to: a},
      manual: {cost: 5, next: [{to: c, p: 0.9}], failure_cost: 1}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.8}], failure_cost: 3},
      manual: {cost: 2, next: [{to: g, p: 0.9}], failure_cost: 3, failure_to: c}}
  g: {goal: true}
"""

TASKS = {"tutorial": TUTORIAL, "mixed": MIXED}
TRIALS = 1500


def plans(task):
    sw = task.switchable
    return [tuple(s for s, on in zip(sw, bits, strict=True) if on)
            for bits in itertools.product((False, True), repeat=len(sw))]


def step(task, autonomous, nid):
    """(mode cost, success probability, outcome cost, failure cost) of node ``nid`` under the plan."""
    n = task.nodes[nid]
    mode = n.mode_for(n.subtask in autonomous) if n.kind != "fixed" else next(iter(n.modes.values()))
    (g,) = mode.groups
    (o,) = g.outcomes
    return mode.cost, o.p, o.cost, g.failure_cost


def node_of_action(task, aid):
    if aid.startswith("Fixed_"):
        return next(nid for nid in task.nodes if f"Fixed_{bt_id(nid)}" == aid)
    (nid,) = [nid for nid, n in task.nodes.items() if n.subtask and aid.startswith(bt_id(n.subtask))]
    return nid


def check_against_the_engine(task, autonomous, outcomes):
    """``outcomes``: (reached the goal, cost) per trial; both within 4.5 standard errors."""
    res = vaplan.expected_cost(task, autonomous)
    wins = [w for w, _ in outcomes]
    costs = [c for _, c in outcomes]
    n = len(outcomes)
    p = res.success_probability
    assert abs(sum(wins) / n - p) <= 4.5 * math.sqrt(max(p * (1 - p), 1e-4) / n), (autonomous, sum(wins) / n, p)
    mean = sum(costs) / n
    sd = math.sqrt(sum((c - mean) ** 2 for c in costs) / (n - 1))
    assert abs(mean - res.expected_cost) <= 4.5 * sd / math.sqrt(n) + 1e-9, (autonomous, mean, res.expected_cost)


@pytest.mark.parametrize("name", sorted(TASKS))
def test_behaviortree_cpp_runs_the_priced_plan(name):
    btcpp = require_module("behaviortreepy", hint="pip install 'vaplan[bt]'")
    task = vaplan.loads_task(TASKS[name])
    for k, auto in enumerate(plans(task)):
        xml = to_behaviortree_xml(task, autonomous=auto, max_attempts=-1)
        root = ET.fromstring(xml)
        rng = random.Random(k)
        spent = [0.0]

        def make(aid, auto=auto, rng=rng, spent=spent):
            nid = node_of_action(task, aid)

            def tick(_node):
                cost, p, out_cost, fail_cost = step(task, auto, nid)
                ok = rng.random() < p
                spent[0] += cost + (out_cost if ok else fail_cost)
                return btcpp.NodeStatus.SUCCESS if ok else btcpp.NodeStatus.FAILURE
            return tick

        factory = btcpp.BehaviorTreeFactory()
        for a in root.find("TreeNodesModel"):
            factory.register_simple_action(a.get("ID"), make(a.get("ID")))
        factory.register_behavior_tree_from_text(xml)
        tree = factory.create_tree(root.get("main_tree_to_execute"))
        outcomes = []
        for _ in range(TRIALS):  # one run per tick: the actions never return RUNNING
            spent[0] = 0.0
            status = tree.tick_once()
            assert status != btcpp.NodeStatus.RUNNING
            outcomes.append((status == btcpp.NodeStatus.SUCCESS, spent[0]))
        check_against_the_engine(task, auto, outcomes)


@pytest.mark.parametrize("name", sorted(TASKS))
def test_py_trees_runs_the_priced_plan(name):
    py_trees = require_module("py_trees", hint="pip install 'vaplan[bt]'")
    from vaplan.runtime.bt import task_sequence

    S = py_trees.common.Status
    task = vaplan.loads_task(TASKS[name])

    class Module(py_trees.behaviour.Behaviour):
        def __init__(self, nid, rng, spent, auto):
            super().__init__(f"{nid}")
            self.nid, self.rng, self.spent, self.auto = nid, rng, spent, auto

        def update(self):
            cost, p, out_cost, fail_cost = step(task, self.auto, self.nid)
            ok = self.rng.random() < p
            self.spent[0] += cost + (out_cost if ok else fail_cost)
            return S.SUCCESS if ok else S.FAILURE

    for k, auto in enumerate(plans(task)):
        rng, spent = random.Random(100 + k), [0.0]
        behaviours = {}
        for nid, n in task.nodes.items():
            if n.kind == "fixed":
                behaviours[nid] = Module(nid, rng, spent, auto)
            elif n.subtask is not None:
                behaviours[n.subtask] = (Module(nid, rng, spent, auto), Module(nid, rng, spent, auto))
        root = task_sequence(task, behaviours, set(auto), max_attempts=-1)
        outcomes = []
        for _ in range(TRIALS):
            spent[0] = 0.0
            root.stop(S.INVALID)
            while True:
                root.tick_once()
                if root.status != S.RUNNING:
                    break
            outcomes.append((root.status == S.SUCCESS, spent[0]))
        check_against_the_engine(task, auto, outcomes)


def test_py_trees_refuses_a_failure_transition_it_cannot_hold():
    py_trees = require_module("py_trees", hint="pip install 'vaplan[bt]'")
    from vaplan.errors import PlanError
    from vaplan.runtime.bt import task_sequence

    task = vaplan.loads_task(MIXED.replace("failure_cost: 3, failure_to: c", "failure_cost: 3, failure_to: b"))
    ok = py_trees.behaviours.Success
    pairs = {s: (ok(f"{s}a"), ok(f"{s}m")) for s in task.subtasks}
    with pytest.raises(PlanError, match="node 'c' \\(manual\\): a failure transition to 'b' has no sequence form"):
        task_sequence(task, pairs, set())
