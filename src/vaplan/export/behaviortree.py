"""Export a plan as BehaviorTree.CPP (v4) XML.

Layout:

- the main tree sets one blackboard entry per switchable subtask, ``<S>_mode`` = ``autonomous`` |
  ``manual`` as the plan says (a ``Script`` node), then runs the start node's subtree;
- each subtask ``S`` is a subtree ``S``: a ``Switch2`` on ``{S_mode}`` between the actions
  ``SAutonomous`` and ``SManual`` (so changing the blackboard entry re-plans without reloading the
  XML); a subtask that is not switchable is its one action. A module's failure is what its outcome
  group says and nothing else -- a retry, a restart, or an abort -- so the tree runs the plan
  whose expected cost was computed (no other module is tried after a failure);
- each graph node ``n`` is a subtree ``node_n``: a ``Sequence`` of its subtask (or its fixed step,
  action ``Fixed_n``) and its successors. Several successors (alternative outcomes) become a
  ``Fallback`` ordered by their outcome probability under the plan, highest first; a goal is
  ``AlwaysSuccess``.

Loops (a group's ``failure_to``, an outcome back to an earlier node) become decorators where the
tree's structure allows it:

- ``failure_to`` the node itself (a retry): its subtask is wrapped in ``RetryUntilSuccessful``;
- ``failure_to`` the start node, or an outcome back to the start node (a restart): the start
  node's subtree runs inside a root ``RetryUntilSuccessful``; the back edge is an ``AlwaysFailure``
  leaf (``restart``) after the node's other successors, so the tree restarts when they fail (a
  tree cannot see which outcome a module reached). Terminal failures (groups without ``failure_to``,
  and retries past their cap) then set the blackboard entry ``vaplan_abort`` (``_onFailure``); the
  retried body then ends the restarts at once (``_successIf``) and a ``ScriptCondition`` after the
  restart decorator fails the tree, so an abort is never restarted (also with unbounded attempts);
- any other loop (``failure_to`` or an outcome to an intermediate earlier node) has no decorator
  form in a tree without jumps: the XML says so in a comment at that node, the exporter warns
  (:class:`~vaplan.errors.VaplanWarning`), and the tree treats that transition as a failure.

``num_attempts`` of every retry decorator is ``max_attempts`` (default 100, the executive's
``FailureHandling.max_failures``): past it the retry fails, as the executive aborts.

Outcome groups (Models I/II) follow the group the planner takes (:func:`vaplan.engine.chosen_groups`).
Every action ID is declared in ``TreeNodesModel`` (Groot loads the file as is).

A task with modes of its own runs a *modes plan* (subtask -> mode): each assignable node's step is
the action of the mode it runs under the plan (:func:`vaplan.model.resolve`, the nearest degree),
``<S><Mode>`` (:func:`action_id`, e.g. ``P1AutonomousCascade``), with no switch and no blackboard
entries for the plan (a node whose subtask's mode it does not offer runs another mode than its
neighbours, so one switch per subtask would not say what runs).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from xml.etree import ElementTree as ET

from vaplan._checks import check_int
from vaplan.engine import chosen_groups, plan_vector
from vaplan.errors import PlanError, VaplanWarning
from vaplan.model import (
    AUTONOMOUS,
    MANUAL,
    Task,
    check_modes_plan,
    fixed_view,
    modes_for_plan,
    modes_of_autonomous,
)

__all__ = ["to_behaviortree_xml", "bt_id", "action_id", "ABORT_KEY"]

#: The blackboard entry a terminal failure sets when the tree restarts on other failures.
ABORT_KEY = "vaplan_abort"


def bt_id(text: str) -> str:
    """A BehaviorTree.CPP identifier from a task id (non-alphanumerics become ``_``).

    Parameters
    ----------
    text : str
        A node or subtask id.

    Returns
    -------
    str
        The identifier.
    """
    s = re.sub(r"[^0-9A-Za-z_]", "_", text)
    return s if s and not s[0].isdigit() else f"_{s}"


def action_id(subtask: str, mode: str) -> str:
    """The action ID of ``subtask`` run in ``mode``: :func:`bt_id` of the subtask, then the mode's
    words capitalised and joined (``P1``, ``autonomous_cascade`` -> ``P1AutonomousCascade``).

    Parameters
    ----------
    subtask, mode : str
        A subtask id and a mode name.

    Returns
    -------
    str
        The identifier.
    """
    return bt_id(subtask) + "".join(w[:1].upper() + w[1:] for w in re.split(r"[^0-9A-Za-z]+", mode))


def _modes_plan(task: Task, autonomous: Iterable[str], modes: Mapping[str, str] | None):
    """``(node -> mode, (node, mode) -> group)`` of a modes plan on a task with modes of its own."""
    plan = check_modes_plan(task, modes) if modes is not None else modes_of_autonomous(task, autonomous)
    runs = modes_for_plan(task, plan)
    ids: dict[str, tuple[str, str]] = {}
    for nid, n in task.nodes.items():
        if n.kind == "assignable":
            sub = n.subtask
            assert sub is not None
            aid = action_id(sub, runs[nid])
            if ids.setdefault(aid, (sub, runs[nid])) != (sub, runs[nid]):
                other = ids[aid]
                raise PlanError(f"behaviortree export: {sub}={runs[nid]} and {other[0]}={other[1]} have the same "
                                f"action ID {aid}; rename one")
    view = chosen_groups(fixed_view(task, plan), (), every_mode=True)
    return runs, {(nid, runs[nid]): gi for (nid, _), gi in view.items()}, plan


def _success(task: Task, subtask: str, mode: str, groups) -> float:
    """Estimated success probability of a subtask's mode: the mean over its nodes of the followed
    group's success probability."""
    ps = []
    for nid in task.nodes_of.get(subtask, ()):
        md = task.nodes[nid].modes.get(mode)
        if md is not None:
            ps.append(md.groups[groups.get((nid, mode), 0)].success_probability)
    return sum(ps) / len(ps) if ps else 0.0


def _followed(task: Task, modes, groups) -> dict:
    """node -> the outcome group the plan follows there (goals excluded)."""
    return {nid: n.modes[modes[nid]].groups[groups.get((nid, modes[nid]), 0)]
            for nid, n in task.nodes.items() if not n.is_goal}


def _walk(task: Task, followed) -> tuple[list[str], set[tuple[str, str]]]:
    """Nodes reachable from the start along the followed outcomes (depth-first preorder) and the
    back edges (an outcome to a node on the current path): what a tree cannot nest."""
    order: list[str] = []
    back: set[tuple[str, str]] = set()
    on_path: set[str] = set()
    seen: set[str] = set()

    def targets(nid):
        g = followed.get(nid)
        return [o.to for o in g.outcomes] if g is not None else []

    stack = [(task.start, iter(targets(task.start)))]
    seen.add(task.start)
    on_path.add(task.start)
    order.append(task.start)
    while stack:
        nid, it = stack[-1]
        for t in it:
            if t in on_path:
                back.add((nid, t))
            elif t not in seen:
                seen.add(t)
                on_path.add(t)
                order.append(t)
                stack.append((t, iter(targets(t))))
                break
        else:
            stack.pop()
            on_path.discard(nid)
    return order, back


def to_behaviortree_xml(task: Task, autonomous: Iterable[str] = (), *, max_attempts: int = 100,
                        modes: Mapping[str, str] | None = None) -> str:
    """BehaviorTree.CPP v4 XML running ``task`` under the plan ``autonomous`` (see module docstring).

    Parameters
    ----------
    task : Task
    autonomous : iterable of str
        The plan's autonomous subtasks (on a task with modes of its own: the first mode of degree 1
        for these, the lowest-degree mode for the rest).
    modes : mapping of str to str, optional
        A modes plan (subtask -> mode) instead of ``autonomous`` on a task with modes of its own;
        on a two-mode task its ``autonomous`` subtasks.
    max_attempts : int
        ``num_attempts`` of the retry and restart decorators (``-1``: unbounded).

    Returns
    -------
    str
        The XML document.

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
    attempts = _attempts(max_attempts)
    plan = _plan_of(task, autonomous, modes)
    build = _Build(task, plan, attempts)
    build.main_tree()
    for nid in build.order:
        if not task.nodes[nid].is_goal:
            build.node_tree(nid)
    for s in build.used_subtasks:
        _subtask_tree(build.root, task, s, plan.auto, plan.groups, build.actions)
    model = ET.SubElement(build.root, "TreeNodesModel")
    for aid in dict.fromkeys(build.actions):
        ET.SubElement(model, "Action", ID=aid)
    ET.indent(build.root, space="  ")
    for msg in build.notes:
        warnings.warn(f"behaviortree export: {msg}", VaplanWarning, stacklevel=2)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(build.root, encoding="unicode") + "\n"


def _attempts(max_attempts: int) -> str:
    """``num_attempts`` of the retry and restart decorators: an integer >= 1, or -1 (unbounded)."""
    attempts_cap = check_int(max_attempts, "max_attempts", error=PlanError)
    if attempts_cap != -1:  # -1: unbounded
        check_int(attempts_cap, "max_attempts other than -1 (unbounded)", low=1, error=PlanError)
    return str(attempts_cap)


@dataclass(frozen=True)
class _Plan:
    """What the tree runs: ``runs`` node -> mode, ``groups`` (node, mode) -> the followed group;
    ``auto`` the autonomous subtasks of a two-mode plan (empty on a task with modes), ``title`` the
    main sequence's name and ``code`` the plan's blackboard assignments."""

    multi: bool
    runs: Mapping[str, str]
    groups: Mapping
    auto: set[str]
    title: str
    code: tuple[str, ...]


def _plan_of(task: Task, autonomous: Iterable[str], modes: Mapping[str, str] | None) -> _Plan:
    """The plan checked and resolved (a modes plan, or the autonomous subtasks of a two-mode one)."""
    if task.multimode:
        runs, groups, mplan = _modes_plan(task, autonomous, modes)
        title = f"{task.name} (modes: {', '.join(f'{s}={m}' for s, m in mplan.items()) or 'none'})"
        return _Plan(True, runs, groups, set(), title, ())
    if modes is not None:
        autonomous = [s for s, m in check_modes_plan(task, modes).items() if m == AUTONOMOUS]
    plan = list(autonomous)
    plan_vector(task, plan)  # unknown subtasks -> PlanError
    auto = set(plan)
    runs = modes_for_plan(task, plan)
    groups = chosen_groups(task, tuple(s for s in task.switchable if s in auto))
    title = f"{task.name} (autonomous: {', '.join(s for s in task.switchable if s in auto) or 'none'})"
    code = tuple(f"{bt_id(s)}_mode:='{AUTONOMOUS if s in auto else MANUAL}'" for s in task.switchable)
    return _Plan(False, runs, groups, auto, title, code)


class _Build:
    """The XML tree being built: the main tree, then one subtree per reached node (the order of
    :func:`_walk`), collecting the action IDs, the subtasks used and the notes to warn about."""

    def __init__(self, task: Task, plan: _Plan, attempts: str) -> None:
        self.task, self.plan, self.attempts = task, plan, attempts
        self.followed = _followed(task, plan.runs, plan.groups)
        self.order, self.back = _walk(task, self.followed)
        start = task.start
        self.restarts = any(t == start for _, t in self.back) or any(
            nid != start and self.followed[nid].failure_to == start for nid in self.order if nid in self.followed)
        self.root = ET.Element("root", BTCPP_format="4", main_tree_to_execute=bt_id(task.name))
        self.notes: list[str] = []
        self.actions: list[str] = []
        self.used_subtasks: list[str] = []

    def main_tree(self) -> None:
        """The plan's blackboard entries, then the start node's subtree (inside the restart
        decorator when some failure restarts)."""
        start, restarts = self.task.start, self.restarts
        main = ET.SubElement(self.root, "BehaviorTree", ID=bt_id(self.task.name))
        seq = ET.SubElement(main, "Sequence", name=self.plan.title)
        code = [*self.plan.code, *([f"{ABORT_KEY}:=false"] if restarts else [])]
        if code:
            ET.SubElement(seq, "Script", name="plan", code="; ".join(code))
        body = seq
        if restarts:
            retry = ET.SubElement(seq, "RetryUntilSuccessful", num_attempts=self.attempts,
                                  name=f"restart from {start} on a failure that restarts")
            body = ET.SubElement(retry, "Sequence", name="attempt", _successIf=ABORT_KEY)
        ET.SubElement(body, "SubTree", ID=f"node_{bt_id(start)}", _autoremap="true")
        if restarts:  # an abort ended the restarts (the attempt "succeeded" at once): the tree fails
            ET.SubElement(seq, "ScriptCondition", name="not aborted", code=f"{ABORT_KEY} == false")

    def node_tree(self, nid: str) -> None:
        """The subtree ``node_<nid>``: the node's step (in its retry decorator when it fails into
        itself), then its successors."""
        start = self.task.start
        tree = ET.SubElement(self.root, "BehaviorTree", ID=f"node_{bt_id(nid)}")
        node_seq = ET.SubElement(tree, "Sequence", name=nid)
        g = self.followed[nid]
        dest = g.failure_to
        parent = node_seq
        if dest == nid:
            parent = ET.SubElement(node_seq, "RetryUntilSuccessful", num_attempts=self.attempts,
                                   name=f"retry {nid} (failure_to itself, failure cost {g.failure_cost:g})")
        step = self._step(parent, nid, g)
        terminal = step if parent is node_seq else parent
        if dest is not None and dest != nid and dest != start:
            msg = (f"{nid}: the failure transition to {dest} (failure_to) has no decorator form here "
                   f"(only retries of the node itself and restarts from {start} do); this tree treats "
                   f"that failure as terminal")
            self.notes.append(msg)
            node_seq.insert(0, ET.Comment(f" vaplan: {msg} "))
        if self.restarts and (dest != start or dest == nid):  # terminal here: do not restart
            terminal.set("_onFailure", f"{ABORT_KEY}:=true")
        self._successors(node_seq, nid, g)

    def _step(self, parent: ET.Element, nid: str, g) -> ET.Element:
        """The node's own step: its fixed action, its mode's action (a modes plan) or its
        subtask's subtree (a two-mode plan)."""
        task, n = self.task, self.task.nodes[nid]
        if n.kind == "fixed":
            aid = f"Fixed_{bt_id(nid)}"
            self.actions.append(aid)
            return ET.SubElement(parent, aid, name=f"fixed step {nid}")
        sub = n.subtask
        assert sub is not None  # an assignable node always names its subtask
        if self.plan.multi:
            mode = self.plan.runs[nid]
            aid = action_id(sub, mode)
            self.actions.append(aid)
            return ET.SubElement(parent, aid, name=f"{sub}: {task.subtasks[sub]} ({mode}, "
                                                   f"p={g.success_probability:.3g})")
        if sub not in self.used_subtasks:
            self.used_subtasks.append(sub)
        return ET.SubElement(parent, "SubTree", ID=bt_id(sub), _autoremap="true")

    def _successors(self, node_seq: ET.Element, nid: str, g) -> None:
        """The followed group's outcomes by probability (a ``Fallback`` when several); loops back
        come last (a leaf that fails: the tree cannot jump)."""
        task, start, back = self.task, self.task.start, self.back
        outs = sorted(g.outcomes, key=lambda o: ((nid, o.to) in back, -o.p))
        succ = node_seq
        if len(outs) > 1:
            succ = ET.SubElement(node_seq, "Fallback", name=f"{nid} successors by probability")
        for o in outs:
            if (nid, o.to) in back:
                if o.to == start:
                    ET.SubElement(succ, "AlwaysFailure", name=f"restart: back to {o.to} (p={o.p:.3g})")
                else:
                    msg = (f"{nid}: the outcome back to {o.to} (a loop) has no decorator form here "
                           f"(only restarts from {start} do); this tree treats it as a failure")
                    self.notes.append(msg)
                    succ.append(ET.Comment(f" vaplan: {msg} "))
                    ET.SubElement(succ, "AlwaysFailure", name=f"loop back to {o.to} (p={o.p:.3g}): not expressible")
            elif task.nodes[o.to].is_goal:
                ET.SubElement(succ, "AlwaysSuccess", name=f"goal {o.to} (p={o.p:.3g})")
            else:
                ET.SubElement(succ, "SubTree", ID=f"node_{bt_id(o.to)}", _autoremap="true",
                              name=f"{o.to} (p={o.p:.3g})")


def _subtask_tree(root, task: Task, s: str, auto: set[str], groups, actions: list[str]) -> None:
    """The subtree of subtask ``s``: the plan's switch between its modules (no fallback: a failure
    is handled as its outcome group says, by the node's subtree)."""
    sid = bt_id(s)
    tree = ET.SubElement(root, "BehaviorTree", ID=sid)
    offered = sorted({m for nid in task.nodes_of[s] for m in task.nodes[nid].modes})
    names = {AUTONOMOUS: f"{sid}Autonomous", MANUAL: f"{sid}Manual"}
    for m in offered:
        actions.append(names[m])
    if s in task.switchable:
        sw = ET.SubElement(tree, "Switch2", name=f"{s}: {task.subtasks[s]}", variable=f"{{{sid}_mode}}",
                           case_1=AUTONOMOUS, case_2=MANUAL)
        for m in (AUTONOMOUS, MANUAL):
            ET.SubElement(sw, names[m], name=f"{names[m]} (p={_success(task, s, m, groups):.3g})")
        ET.SubElement(sw, "AlwaysFailure", name="unknown mode")
    else:
        m = offered[0]
        ET.SubElement(tree, names[m], name=f"{s}: {task.subtasks[s]} (p={_success(task, s, m, groups):.3g})")
