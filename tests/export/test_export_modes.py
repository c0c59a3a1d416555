"""The behavior tree, DOT and drawing of a modes plan; two-mode files' output byte for byte as recorded.

BehaviorTree.CPP (behaviortreepy) runs each exported modes plan of a three-mode task, every action
drawing its module's outcome, and reaches the goal as often and at the mean cost the engine prices
(``expected_cost(modes=...)``), within 4.5 standard errors."""

from __future__ import annotations

import itertools
import math
import pathlib
import random
import re
from xml.etree import ElementTree as ET

import pytest

import vaplan
from support import require_module
from vaplan.cli import main
from vaplan.errors import PlanError
from vaplan.export.behaviortree import action_id, to_behaviortree_xml
from vaplan.export.graph import to_dot, to_svg
from vaplan.model import choices, node_modes

GOLDEN = pathlib.Path(__file__).parent / "golden"
TRIALS = 1500

# three modes, P1's node b offering only two of them (the nearest-degree rule), retries and restarts
GRADED = """
name: graded
modes: {manual: 0, assisted: 0.5, autonomous: 1}
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.7}], failure_cost: 1, failure_to: a},
      assisted: {cost: 3, next: [{to: b, p: 0.85}], failure_cost: 1, failure_to: a},
      manual: {cost: 4, next: [{to: b, p: 0.95}], failure_cost: 2}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.6}], failure_cost: 4, failure_to: a},
      manual: {cost: 5, next: [{to: c, p: 0.9}], failure_cost: 1}}
  c: {subtask: P3, assisted: {cost: 1.5, next: [{to: g, p: 0.85}], failure_cost: 2},
      manual: {cost: 2, next: [{to: g, p: 0.9}], failure_cost: 3, failure_to: c}}
  g: {goal: true}
"""


@pytest.fixture
def graded():
    return vaplan.loads_task(GRADED)


def modes_plans(task):
    ch = choices(task)
    return [dict(zip(ch, combo, strict=True)) for combo in itertools.product(*ch.values())]


def test_behaviortree_cpp_runs_the_priced_modes_plan(graded):
    btcpp = require_module("behaviortreepy", hint="pip install 'vaplan[bt]'")
    plans = modes_plans(graded)
    assert len(plans) == 3 * 2 * 2
    for k, plan in enumerate(plans):
        runs = node_modes(graded, plan)
        by_action = {action_id(graded.nodes[nid].subtask, m): (nid, m) for nid, m in runs.items()
                     if graded.nodes[nid].kind == "assignable"}
        xml = to_behaviortree_xml(graded, modes=plan, max_attempts=-1)
        root = ET.fromstring(xml)
        declared = [a.get("ID") for a in root.find("TreeNodesModel")]
        assert set(declared) <= set(by_action)
        rng = random.Random(k)
        spent = [0.0]

        def make(aid, rng=rng, spent=spent, by_action=by_action):
            nid, mode = by_action[aid]
            md = graded.nodes[nid].modes[mode]
            (g,) = md.groups
            (o,) = g.outcomes

            def tick(_node):
                ok = rng.random() < o.p
                spent[0] += md.cost + (o.cost if ok else g.failure_cost)
                return btcpp.NodeStatus.SUCCESS if ok else btcpp.NodeStatus.FAILURE
            return tick

        factory = btcpp.BehaviorTreeFactory()
        for aid in declared:
            factory.register_simple_action(aid, make(aid))
        factory.register_behavior_tree_from_text(xml)
        tree = factory.create_tree(root.get("main_tree_to_execute"))
        outcomes = []
        for _ in range(TRIALS):
            spent[0] = 0.0
            status = tree.tick_once()
            assert status != btcpp.NodeStatus.RUNNING
            outcomes.append((status == btcpp.NodeStatus.SUCCESS, spent[0]))
        res = vaplan.expected_cost(graded, modes=plan)
        n = len(outcomes)
        p = res.success_probability
        wins = sum(w for w, _ in outcomes) / n
        assert abs(wins - p) <= 4.5 * math.sqrt(max(p * (1 - p), 1e-4) / n), (plan, wins, p)
        costs = [c for _, c in outcomes]
        mean = sum(costs) / n
        sd = math.sqrt(sum((c - mean) ** 2 for c in costs) / (n - 1))
        assert abs(mean - res.expected_cost) <= 4.5 * sd / math.sqrt(n) + 1e-9, (plan, mean, res.expected_cost)


def test_each_node_runs_the_action_of_its_resolved_mode(graded):
    xml = to_behaviortree_xml(graded, modes={"P1": "assisted", "P2": "assisted", "P3": "autonomous"})
    root = ET.fromstring(xml)
    steps = {t.get("ID"): [e.tag for e in t.iter()] for t in root.iter("BehaviorTree")}
    assert "P1Assisted" in steps["node_a"]
    assert "P2Manual" in steps["node_b"]  # b offers manual and autonomous: 0.5 ties, manual declared first
    assert "P3Assisted" in steps["node_c"]  # c offers no autonomous: assisted is nearest to 1
    assert "modes: P1=assisted, P2=assisted, P3=autonomous" in xml
    assert {a.get("ID") for a in root.find("TreeNodesModel")} == {"P1Assisted", "P2Manual", "P3Assisted"}


def test_action_ids_and_their_collisions():
    assert action_id("P1", "autonomous_cascade") == "P1AutonomousCascade"
    assert action_id("P1", "manual") == "P1Manual"
    task = vaplan.loads_task("""
name: clash
modes: {manual: 0, a_b: 0.5, aB: 1}
start: a
subtasks: {P1: x}
nodes:
  a: {subtask: P1, a_b: {cost: 1, next: [{to: g, p: 1}]}, aB: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
""")
    assert "<P1AB " in to_behaviortree_xml(task, modes={"P1": "a_b"})  # one node: one of the two runs
    # two nodes of P1, one offering a_b, one aB: under one plan both run, with one action ID
    doc = vaplan.model.task_to_dict(task)
    doc["nodes"]["a"] = {"subtask": "P1", "a_b": {"cost": 1, "next": [{"to": "b", "p": 1}]},
                         "manual": {"cost": 3, "next": [{"to": "b", "p": 1}]}}
    doc["nodes"]["b"] = {"subtask": "P1", "aB": {"cost": 1, "next": [{"to": "g", "p": 1}]},
                         "manual": {"cost": 3, "next": [{"to": "g", "p": 1}]}}
    both = vaplan.model.parse_task(doc, warn=False)
    with pytest.raises(PlanError, match="^behaviortree export: P1=aB and P1=a_b have the same action ID P1AB; "
                                        "rename one$"):
        to_behaviortree_xml(both, modes={"P1": "aB"})


def test_dot_and_the_drawing_show_every_offered_mode(graded):
    plan = {"P1": "autonomous", "P2": "manual", "P3": "assisted"}
    dot = to_dot(graded, modes=plan)
    assert 'label="graded (modes: P1=autonomous, P2=manual, P3=assisted)"' in dot
    assert '"a" [label="a\\nP1: autonomous\\noffers manual, assisted, autonomous", fillcolor="#9ecae1"]' in dot
    assert '"b" [label="b\\nP2: manual\\noffers manual, autonomous", fillcolor="#fdae6b"]' in dot
    assert '"c" [label="c\\nP3: assisted\\noffers manual, assisted", fillcolor="#bcbddc"]' in dot
    assert '"a" -> "a" [label="fail 0.3"' in dot  # autonomous a's failure_to itself
    svg = to_svg(graded, modes=plan, layout="builtin")
    assert "<title>graded (modes: P1=autonomous, P2=manual, P3=assisted)</title>" in svg
    assert '<g class="node assisted" data-node="c"><rect' in svg and 'fill="#bcbddc"' in svg
    assert ">offers manual, assisted</tspan>" in svg
    widths = {float(w) for w in re.findall(r'<rect x="[^"]+" y="[^"]+" width="([0-9.]+)" height="56"', svg)}
    assert widths and min(widths) >= 7 * len("offers manual, assisted, autonomous")  # the longest line fits
    for m in graded.modes:  # the legend
        assert f'font-size="11">{m}</text>' in svg


@pytest.mark.filterwarnings("ignore::vaplan.errors.VaplanWarning")  # failure_to without a tree form
@pytest.mark.parametrize("name, extra", [
    ("disinfection", ()), ("pick_with_resets", ()), ("bin_picking_cluttered", ()),
    ("disinfection_optimum", ("--plan", "optimum")),
])
def test_two_mode_files_export_and_draw_byte_for_byte_as_recorded(capsys, examples_dir, name, extra):
    f = str(examples_dir / (name.removesuffix("_optimum") + ".yaml"))
    kinds = [("xml", ("export", f, "--to", "behaviortree")), ("dot", ("export", f, "--to", "dot"))]
    if not extra:
        kinds.append(("svg", ("draw", f, "--layout", "builtin")))
    for ext, argv in kinds:
        assert main([*argv, *extra]) == 0
        assert capsys.readouterr().out == (GOLDEN / f"{name}.{ext}").read_text(), (name, ext)


@pytest.mark.filterwarnings("ignore::vaplan.errors.VaplanWarning")
def test_the_cli_exports_and_draws_a_modes_plan(capsys, examples_dir, tmp_path):
    f = str(examples_dir / "disinfection_scenes.yaml")
    assert main(["export", f, "--to", "behaviortree", "--plan", "P1=autonomous_cascade,P6=assisted"]) == 0
    xml = capsys.readouterr().out
    assert "<P6Assisted " in xml and "P1=autonomous_cascade" in xml
    assert main(["draw", f, "--plan", "optimum", "-o", str(tmp_path / "s.dot")]) == 0
    dot = (tmp_path / "s.dot").read_text()
    assert "offers manual, assisted, autonomous" in dot and "P6: assisted" in dot
