"""Export a plan as BehaviorTree.CPP (v4) XML.

Layout:

- the main tree sets one blackboard entry per switchable subtask, ``<S>_mode`` = ``autonomous`` |
  ``manual`` as the plan says (a ``Script`` node), then runs the start node's subtree;
- each subtask ``S`` is a subtree ``S``: a ``Fallback`` whose first child is a ``Switch2`` on
  ``{S_mode}`` between the actions ``SAutonomous`` and ``SManual`` (so changing the blackboard entry
  re-plans without reloading the XML), followed by the operator fallback: the subtask's other modules
  ordered by estimated success probability, highest first (the priority fallback of
  BehaviorTree.CPP issues #12 and #328). A subtask run manually by the plan has no fallback;
- each graph node ``n`` is a subtree ``node_n``: a ``Sequence`` of its subtask (or its fixed step,
  action ``Fixed_n``) and its successors. Several successors (alternative outcomes) become a
  ``Fallback`` ordered by their outcome probability under the plan, highest first; a goal is
  ``AlwaysSuccess``.

Outcome groups (Models I/II) follow the group the planner takes (:func:`choose_groups`).
Every action ID is declared in ``TreeNodesModel`` (Groot loads the file as is).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from xml.etree import ElementTree as ET

from vaplan.engine import plan_vector
from vaplan.model import AUTONOMOUS, MANUAL, Task
from vaplan.runtime.executive import choose_groups
from vaplan.runtime.policies import modes_for_plan

__all__ = ["to_behaviortree_xml", "bt_id"]


def bt_id(text: str) -> str:
    """A BehaviorTree.CPP identifier from a task id (non-alphanumerics become ``_``)."""
    s = re.sub(r"[^0-9A-Za-z_]", "_", text)
    return s if s and not s[0].isdigit() else f"_{s}"


def _success(task: Task, subtask: str, mode: str, groups) -> float:
    """Estimated success probability of a subtask's mode: the mean over its nodes of the followed
    group's success probability."""
    ps = []
    for nid in task.nodes_of.get(subtask, ()):
        md = task.nodes[nid].modes.get(mode)
        if md is not None:
            ps.append(md.groups[groups.get((nid, mode), 0)].success_probability)
    return sum(ps) / len(ps) if ps else 0.0


def to_behaviortree_xml(task: Task, autonomous: Iterable[str] = ()) -> str:
    """BehaviorTree.CPP v4 XML running ``task`` under the plan ``autonomous`` (see module docstring).

    Examples
    --------
    >>> import vaplan
    >>> t = vaplan.loads_task('''
    ... name: toy
    ... start: a
    ... subtasks: {P1: pick}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {cost: 2, next: [{to: g, p: 0.9}], failure_cost: 10},
    ...       manual: {cost: 5, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> xml = to_behaviortree_xml(t, autonomous=["P1"])
    >>> "P1_mode:=&apos;autonomous&apos;" in xml or "P1_mode:='autonomous'" in xml
    True
    """
    plan = list(autonomous)
    plan_vector(task, plan)  # unknown subtasks -> PlanError
    auto = set(plan)
    modes = modes_for_plan(task, plan)
    groups = choose_groups(task, tuple(s for s in task.switchable if s in auto))
    main_id = bt_id(task.name)
    root = ET.Element("root", BTCPP_format="4", main_tree_to_execute=main_id)
    actions: list[str] = []

    main = ET.SubElement(root, "BehaviorTree", ID=main_id)
    seq = ET.SubElement(main, "Sequence", name=f"{task.name} (autonomous: {', '.join(s for s in task.switchable if s in auto) or 'none'})")
    if task.switchable:
        code = "; ".join(f"{bt_id(s)}_mode:='{AUTONOMOUS if s in auto else MANUAL}'" for s in task.switchable)
        ET.SubElement(seq, "Script", name="plan", code=code)
    ET.SubElement(seq, "SubTree", ID=f"node_{bt_id(task.start)}", _autoremap="true")

    used_subtasks: list[str] = []
    for nid in task.topological_order:
        n = task.nodes[nid]
        if n.is_goal or nid not in task.reachable():
            continue
        tree = ET.SubElement(root, "BehaviorTree", ID=f"node_{bt_id(nid)}")
        body = ET.SubElement(tree, "Sequence", name=nid)
        if n.kind == "fixed":
            aid = f"Fixed_{bt_id(nid)}"
            actions.append(aid)
            ET.SubElement(body, aid, name=f"fixed step {nid}")
        else:
            sid = bt_id(n.subtask)
            if n.subtask not in used_subtasks:
                used_subtasks.append(n.subtask)
            ET.SubElement(body, "SubTree", ID=sid, _autoremap="true")
        mode = modes[nid]
        g = n.modes[mode].groups[groups.get((nid, mode), 0)]
        outs = sorted(g.outcomes, key=lambda o: -o.p)
        parent = body
        if len(outs) > 1:
            parent = ET.SubElement(body, "Fallback", name=f"{nid} successors by probability")
        for o in outs:
            if task.nodes[o.to].is_goal:
                ET.SubElement(parent, "AlwaysSuccess", name=f"goal {o.to} (p={o.p:.3g})")
            else:
                ET.SubElement(parent, "SubTree", ID=f"node_{bt_id(o.to)}", _autoremap="true",
                              name=f"{o.to} (p={o.p:.3g})")

    for s in used_subtasks:
        sid = bt_id(s)
        tree = ET.SubElement(root, "BehaviorTree", ID=sid)
        offered = sorted({m for nid in task.nodes_of[s] for m in task.nodes[nid].modes})
        fb = ET.SubElement(tree, "Fallback", name=f"{s}: {task.subtasks[s]}")
        names = {AUTONOMOUS: f"{sid}Autonomous", MANUAL: f"{sid}Manual"}
        for m in offered:
            actions.append(names[m])
        if s in task.switchable:
            sw = ET.SubElement(fb, "Switch2", variable=f"{{{sid}_mode}}", case_1=AUTONOMOUS, case_2=MANUAL)
            for m in (AUTONOMOUS, MANUAL):
                ET.SubElement(sw, names[m], name=f"{names[m]} (p={_success(task, s, m, groups):.3g})")
            ET.SubElement(sw, "AlwaysFailure", name="unknown mode")
            chosen = AUTONOMOUS if s in auto else MANUAL
        else:
            chosen = offered[0]
            ET.SubElement(fb, names[chosen], name=f"{names[chosen]} (p={_success(task, s, chosen, groups):.3g})")
        if chosen == AUTONOMOUS:
            rest = sorted((m for m in offered if m != chosen), key=lambda m: -_success(task, s, m, groups))
            for m in rest:
                ET.SubElement(fb, names[m], name=f"operator fallback (p={_success(task, s, m, groups):.3g})")

    model = ET.SubElement(root, "TreeNodesModel")
    for aid in dict.fromkeys(actions):
        ET.SubElement(model, "Action", ID=aid)
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
