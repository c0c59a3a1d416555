"""The exported BehaviorTree.CPP XML loads and ticks in BehaviorTree.CPP v4 itself (behaviortreepy).

Every action of the exported tree is registered with a scripted callback; the ticked actions are
compared with the path the plan takes through the task graph (a plain walk of the graph).
"""

from __future__ import annotations

import pathlib
from xml.etree import ElementTree as ET

import pytest

import vaplan
from support import require_module
from vaplan.export.behaviortree import bt_id, to_behaviortree_xml
from vaplan.runtime import choose_groups

btcpp = require_module("behaviortreepy", hint="BehaviorTree.CPP v4 bindings: pip install 'vaplan[bt]'")

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


def run_tree(xml: str, script=None):
    """Load ``xml`` in BehaviorTree.CPP, tick it to the end; ``script(action_id, call_no)`` -> True
    for SUCCESS (default: always). Returns (final status, ticked action ids in order)."""
    root = ET.fromstring(xml)
    factory = btcpp.BehaviorTreeFactory()
    calls: list[str] = []
    counts: dict[str, int] = {}

    def make(aid):
        def tick(_node):
            counts[aid] = counts.get(aid, 0) + 1
            calls.append(aid)
            ok = True if script is None else script(aid, counts[aid])
            return btcpp.NodeStatus.SUCCESS if ok else btcpp.NodeStatus.FAILURE
        return tick

    for a in root.find("TreeNodesModel"):
        factory.register_simple_action(a.get("ID"), make(a.get("ID")))
    factory.register_behavior_tree_from_text(xml)
    tree = factory.create_tree(root.get("main_tree_to_execute"))
    status = tree.tick_while_running()
    return status, calls


def plan_path(task, autonomous):
    """The actions a plan runs when every module succeeds and takes its most likely outcome."""
    auto = set(autonomous)
    chosen = choose_groups(task, tuple(s for s in task.switchable if s in auto))
    node, out = task.start, []
    while not task.nodes[node].is_goal:
        n = task.nodes[node]
        if n.kind == "fixed":
            mode = "fixed"
            out.append(f"Fixed_{bt_id(node)}")
        else:
            mode = ("autonomous" if n.subtask in auto else "manual") if n.switchable else next(iter(n.modes))
            out.append(f"{bt_id(n.subtask)}{mode.capitalize()}")
        g = n.modes[mode].groups[chosen.get((node, mode), 0)]
        node = max(g.outcomes, key=lambda o: o.p).to
    return out


@pytest.mark.parametrize("name", ["pick_and_place_vap", "bin_picking_uncluttered", "disinfection"])
def test_exported_trees_load_and_tick_in_behaviortree_cpp(name):
    import warnings

    from vaplan.errors import VaplanWarning

    task = vaplan.load_task(EXAMPLES / f"{name}.yaml")
    for lv in vaplan.levels(task).levels:
        with warnings.catch_warnings():  # a failure_to an intermediate node is named, then dropped
            warnings.simplefilter("ignore", VaplanWarning)
            xml = to_behaviortree_xml(task, autonomous=lv.autonomous)
        status, calls = run_tree(xml)
        assert status == btcpp.NodeStatus.SUCCESS
        assert calls == plan_path(task, lv.autonomous)


def test_a_failing_autonomous_module_is_not_handed_to_the_operator():
    """The plan prices an autonomous failure as its group says (here: an abort, no failure_to):
    the tree fails there; it does not try the manual module (a plan that was never priced)."""
    task = vaplan.loads_task(ABORTS)
    status, calls = run_tree(to_behaviortree_xml(task, autonomous=["P1"]), lambda a, k: a != "P1Autonomous")
    assert status == btcpp.NodeStatus.FAILURE
    assert calls == ["P1Autonomous"]


ABORTS = """
name: aborts
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 1},
      manual: {cost: 5, next: [{to: b, p: 0.99}], failure_cost: 1}}
  b: {subtask: P2, autonomous: {cost: 1, next: [{to: g, p: 0.7}], failure_cost: 3},
      manual: {cost: 4, next: [{to: g, p: 0.95}], failure_cost: 3}}
  g: {goal: true}
"""


LOOPS = """
name: loops
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 1, failure_to: a}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.8}], failure_cost: 4, failure_to: a}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.9}], failure_cost: 30}}
  g: {goal: true}
"""


def fails_first(times: dict[str, int]):
    """Each action in ``times`` fails that many times (counted over the whole run), then succeeds."""
    return lambda aid, k: k > times.get(aid, 0)


def test_retries_and_restarts_tick_in_behaviortree_cpp():
    task = vaplan.loads_task(LOOPS)
    xml = to_behaviortree_xml(task, autonomous=["P1", "P2", "P3"], max_attempts=5)
    root = ET.fromstring(xml)
    assert root.find(".//RetryUntilSuccessful[@name]") is not None
    ok = btcpp.NodeStatus.SUCCESS
    # a retry of a itself (failure_to: a): two failures, then on
    status, calls = run_tree(xml, fails_first({"P1Autonomous": 2}))
    assert status == ok and calls == ["P1Autonomous"] * 3 + ["P2Autonomous", "P3Autonomous"]
    # b fails once: a restart from a
    status, calls = run_tree(xml, fails_first({"P2Autonomous": 1}))
    assert status == ok and calls == ["P1Autonomous", "P2Autonomous", "P1Autonomous", "P2Autonomous", "P3Autonomous"]
    # c's failure is terminal: the tree fails without restarting
    status, calls = run_tree(xml, fails_first({"P3Autonomous": 1}))
    assert status == btcpp.NodeStatus.FAILURE and calls == ["P1Autonomous", "P2Autonomous", "P3Autonomous"]
    # restarts are capped by max_attempts, then the tree fails
    status, calls = run_tree(xml, fails_first({"P2Autonomous": 99}))
    assert status == btcpp.NodeStatus.FAILURE and calls.count("P2Autonomous") == 5


MIDDLE = """
name: middle loop
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.8}], failure_cost: 1}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.9}], failure_cost: 2, failure_to: b}}
  g: {goal: true}
"""


def test_a_loop_without_a_decorator_form_is_named_in_the_xml_and_a_warning():
    task = vaplan.loads_task(MIDDLE)
    with pytest.warns(vaplan.errors.VaplanWarning, match="c: the failure transition to b"):
        xml = to_behaviortree_xml(task, autonomous=["P1", "P2", "P3"])
    assert "<!-- vaplan: c: the failure transition to b (failure_to) has no decorator form" in xml
    status, calls = run_tree(xml, fails_first({"P3Autonomous": 1}))
    assert status == btcpp.NodeStatus.FAILURE and calls == ["P1Autonomous", "P2Autonomous", "P3Autonomous"]


REGRASP = """
name: regrasp
start: a
subtasks: {P1: find, P2: grasp}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: g, p: 0.3}, {to: a, p: 0.6}], failure_cost: 1}}
  g: {goal: true}
"""


def test_an_outcome_back_to_the_start_is_a_restart_leaf():
    task = vaplan.loads_task(REGRASP)
    xml = to_behaviortree_xml(task, autonomous=["P1", "P2"], max_attempts=3)
    root = ET.fromstring(xml)
    assert root.find(".//BehaviorTree[@ID='node_b']//AlwaysFailure").get("name").startswith("restart: back to a")
    assert root.find(".//BehaviorTree[@ID='node_b']//Fallback/SubTree") is None  # no recursive subtree
    fb = root.find(".//BehaviorTree[@ID='node_b']//Fallback")
    assert [c.tag for c in fb] == ["AlwaysSuccess", "AlwaysFailure"]  # the loop back comes last
    assert root.find(".//RetryUntilSuccessful") is not None
    status, calls = run_tree(xml)
    assert status == btcpp.NodeStatus.SUCCESS and calls == ["P1Autonomous", "P2Autonomous"]
