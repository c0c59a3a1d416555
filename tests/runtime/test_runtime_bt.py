"""py_trees integration and BehaviorTree.CPP XML export."""

from __future__ import annotations

import pathlib
from xml.etree import ElementTree as ET

import py_trees
import pytest

import vaplan
from vaplan.errors import PlanError
from vaplan.export.behaviortree import bt_id, to_behaviortree_xml
from vaplan.runtime import Executive, ScriptedOperator, VapThreshold
from vaplan.runtime.bt import PlanSwitch, task_sequence

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"
S = py_trees.common.Status


class Counting(py_trees.behaviour.Behaviour):
    """Returns RUNNING ``running`` times, then SUCCESS; counts ticks and terminations."""

    def __init__(self, name, running=0):
        super().__init__(name)
        self.running = running
        self.ticks = 0
        self.terminated = []

    def initialise(self):
        self.left = self.running

    def update(self):
        self.ticks += 1
        if self.left > 0:
            self.left -= 1
            return S.RUNNING
        return S.SUCCESS

    def terminate(self, new_status):
        self.terminated.append(new_status)


def test_switch_rereads_the_plan_on_every_tick():
    plan = {"P1"}
    robot, human = Counting("robot", running=5), Counting("human", running=1)
    sw = PlanSwitch("P1", robot, human, plan)
    sw.tick_once()
    assert (sw.status, sw.chosen, robot.ticks, human.ticks) == (S.RUNNING, "autonomous", 1, 0)
    plan.discard("P1")  # the operator takes over mid-subtask
    sw.tick_once()
    assert sw.chosen == "manual" and S.INVALID in robot.terminated and human.ticks == 1
    sw.tick_once()
    assert sw.status == S.SUCCESS and robot.ticks == 1


def test_plan_sources():
    task = vaplan.load_task(EXAMPLES / "pick_and_place_vap.yaml")
    op = ScriptedOperator()
    pol = VapThreshold(len(task.switchable))
    ex = Executive(task, pol, operator=op)
    first = task.switchable[0]
    for src in (pol, ex, lambda: [first], [first]):
        sw = PlanSwitch(first, Counting("a"), Counting("m"), src)
        sw.tick_once()
        assert sw.chosen == "autonomous"
    with pytest.raises(PlanError, match="cannot read a plan"):
        PlanSwitch(first, Counting("a"), Counting("m"), 42)


def test_task_sequence_follows_a_level_change_between_ticks():
    task = vaplan.load_task(EXAMPLES / "pick_and_place_vap.yaml")
    plan: set[str] = set()
    pairs = {s: (Counting(f"{s}-auto", 1), Counting(f"{s}-manual", 1)) for s in task.switchable}
    fixed = {nid: Counting(nid) for nid, n in task.nodes.items() if n.kind == "fixed"}
    root = task_sequence(task, {**pairs, **fixed}, plan)
    tree = py_trees.trees.BehaviourTree(root)
    tree.tick()  # every subtask manual: the first one starts
    first, rest = task.switchable[0], task.switchable[1:]
    assert pairs[first][1].status == S.RUNNING
    plan.update(task.switchable)  # operator raises A_L to K between ticks
    for _ in range(3 * len(task.switchable)):
        tree.tick()
        if root.status == S.SUCCESS:
            break
    assert root.status == S.SUCCESS
    assert S.INVALID in pairs[first][1].terminated
    assert all(pairs[s][0].ticks == 2 and pairs[s][1].ticks == 0 for s in rest)
    with pytest.raises(PlanError, match="pair"):
        task_sequence(task, {**fixed}, plan)


def _parse(xml):
    root = ET.fromstring(xml)
    trees = {t.get("ID"): t for t in root.findall("BehaviorTree")}
    return root, trees


@pytest.mark.parametrize("name", ["disinfection", "bin_picking_cluttered", "pick_and_place_vap"])
def test_behaviortree_xml_follows_the_plan(name):
    import warnings

    from vaplan.errors import VaplanWarning

    task = vaplan.load_task(EXAMPLES / f"{name}.yaml")
    for lv in vaplan.levels(task).levels:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always", VaplanWarning)
            xml = to_behaviortree_xml(task, autonomous=lv.autonomous)
        # a failure transition to an intermediate earlier node (the disinfection task's manual P4
        # falls back to alignment) has no decorator form: the export says so, naming it
        for w in seen:
            assert "no decorator form" in str(w.message) and "failure_to" in str(w.message)
        assert ("<!-- vaplan:" in xml) == bool(seen)
        root, trees = _parse(xml)
        assert root.get("BTCPP_format") == "4"
        main = trees[root.get("main_tree_to_execute")]
        code = main.find("Sequence/Script").get("code")
        for s in task.switchable:
            want = "autonomous" if s in lv.autonomous else "manual"
            assert f"{bt_id(s)}_mode:='{want}'" in code
            sub = trees.get(bt_id(s))
            if sub is None:
                continue  # subtask only at nodes unreachable from start
            assert [c.tag for c in sub] == ["Switch2"]  # the plan's module only: no fallback
            sw = sub.find("Switch2")
            assert sw.get("variable") == f"{{{bt_id(s)}_mode}}"
            assert [c.tag for c in sw] == [f"{bt_id(s)}Autonomous", f"{bt_id(s)}Manual", "AlwaysFailure"]
        declared = {a.get("ID") for a in root.find("TreeNodesModel")}
        used = {el.tag for t in trees.values() for el in t.iter()
                if el.tag.endswith(("Autonomous", "Manual")) or el.tag.startswith("Fixed_")}
        assert used <= declared
        for t in trees.values():  # every SubTree reference resolves
            for el in t.iter("SubTree"):
                assert el.get("ID") in trees


BRANCHY = """
name: branchy
start: a
subtasks: {P1: approach}
nodes:
  a:
    subtask: P1
    autonomous: {cost: 1, next: [{to: b, p: 0.2}, {to: c, p: 0.7}], failure_cost: 5}
    manual: {cost: 3, next: [{to: b, p: 0.6}, {to: c, p: 0.3}], failure_cost: 5}
  b: {fixed: {cost: 1, next: [{to: g, p: 1}]}}
  c: {fixed: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


def test_successor_fallback_is_ordered_by_probability():
    task = vaplan.loads_task(BRANCHY)
    for plan, order in (([], ["node_b", "node_c"]), (["P1"], ["node_c", "node_b"])):
        _, trees = _parse(to_behaviortree_xml(task, autonomous=plan))
        fb = trees["node_a"].find("Sequence/Fallback")
        assert [c.get("ID") for c in fb] == order
    with pytest.raises(PlanError, match="unknown subtask"):
        to_behaviortree_xml(task, autonomous=["P9"])


RETRY_IN_PLACE = """
name: retry in place
start: a
subtasks: {P1: pick}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: g, p: 0.9}], failure_cost: 1, failure_to: a},
      manual: {cost: 5, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


@pytest.mark.parametrize("bad, error", [
    (0, "max_attempts other than -1 (unbounded) must be an integer >= 1, got 0"),
    (-2, "max_attempts other than -1 (unbounded) must be an integer >= 1, got -2"),
    (True, "max_attempts must be an integer, got True"),
    (2.5, "max_attempts must be an integer, got 2.5"),
])
def test_max_attempts_is_checked(bad, error):
    task = vaplan.loads_task(RETRY_IN_PLACE)
    with pytest.raises(PlanError) as err:
        to_behaviortree_xml(task, ["P1"], max_attempts=bad)
    assert str(err.value) == error
    for ok, shown in ((-1, "-1"), (3.0, "3")):
        assert f'num_attempts="{shown}"' in to_behaviortree_xml(task, ["P1"], max_attempts=ok)
