"""The thesis' reading of a task file: every failure ends the task at a constant cost (Eq. 3.8,
3.11-3.15 as printed), beside vaplan's reading, where a failure that goes somewhere continues there.

Two readings (``semantics=``) of the same ``vaplan/1`` file:

- ``"finish"`` (vaplan's, the default): a group's failure pays ``failure_cost`` and, with
  ``failure_to``, continues at that node; E is the expected cost to *finish*, restarts included.
- ``"thesis"``: a group's failure is terminal and costs a constant ``C_F``. The thesis keeps its task
  graph acyclic on purpose (Sec. 3.3) and prices a reset or a rectifiable failure with a constant
  (Sec. 5.2): "the difference between expected cost and the cost at this step" for a reset, "the
  feedforward cost" for Model III. Per group, under the plan being evaluated:

  ======================================  ==================================================
  the group has                           ``C_F``
  ======================================  ==================================================
  a ``failure_cost`` (non-zero)           that cost; ``failure_to`` is ignored
  ``failure_to: t`` and no failure cost   ``E(t)`` under the same plan: ahead of the node, the
                                          feedforward cost; back (a reset, a fall-back), the
                                          restart's expected cost to go
  neither                                 0 (an abort, as in the finish reading)
  ======================================  ==================================================

  "No failure cost" means a ``failure_cost`` of 0, written or left out: the format defaults it to
  0 and the model keeps the number only (the writer leaves a zero out), so the two cannot be told
  apart once a file is loaded, and a failure that goes somewhere at no cost at all is what the
  derived constant stands for. ``E(t)`` is the *finish* reading's expected cost to go from ``t``
  under the same plan (restarts included), computed once by the loop solver: where no failure that
  goes somewhere has a cost, the two readings give the same E (one step of the finish reading's
  Bellman equation), and P(goal) is the probability that the pass succeeds (a failure ends it).

  :func:`thesis_task` builds that reading as one task, so every planner runs on it unchanged: the
  file's nodes with each failure that has a cost ending there, and each failure without one going
  to a *copy* of ``t`` (ids ending ``~finish``) in a copy of the graph that keeps the finish
  reading (its goals end at no cost without counting as reached, so P(goal) is the pass's).

A file whose *outcomes* (not its failures) form a cycle has no thesis reading: Eq. 3.8's
back-to-front tiers need an acyclic graph; :func:`thesis_task` refuses it naming the cycle.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from types import MappingProxyType

from vaplan._checks import check_choice
from vaplan.errors import PlanError
from vaplan.model import FIXED, Group, Mode, Node, Task

__all__ = ["SEMANTICS", "FINISH", "THESIS", "check_semantics", "outcome_cycle", "thesis_task",
           "ThesisFailureCost", "thesis_failure_costs", "reading"]

FINISH = "finish"
THESIS = "thesis"
#: The readings of a task file, the default first.
SEMANTICS = (FINISH, THESIS)


def check_semantics(value: object) -> str:
    """``value`` if it names a reading, else a :class:`~vaplan.errors.PlanError` listing them.

    Parameters
    ----------
    value : object
        The requested reading.

    Returns
    -------
    str
        ``"finish"`` or ``"thesis"``.

    Examples
    --------
    >>> from vaplan.engine.thesis import check_semantics
    >>> check_semantics("thesis")
    'thesis'
    """
    return check_choice(value, "semantics", SEMANTICS, error=PlanError)


def outcome_cycle(task: Task) -> list[str] | None:
    """A cycle of the graph of outcomes (failures left out), or None when that graph is acyclic.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    list of str or None
        The cycle's node ids, first node repeated at the end (``["a", "b", "a"]``); the first
        found by a depth-first search in declaration order.

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.engine.thesis import outcome_cycle
    >>> t = vaplan.loads_task('''
    ... name: loop
    ... start: a
    ... subtasks: {s: step}
    ... nodes:
    ...   a: {subtask: s, autonomous: {next: [{to: b, p: 0.5}]}, manual: {next: [{to: g, p: 1}]}}
    ...   b: {fixed: {next: [{to: a, p: 0.5}, {to: g, p: 0.5}]}}
    ...   g: {goal: true}
    ... ''')
    >>> outcome_cycle(t)
    ['a', 'b', 'a']
    """
    return _outcome_order(task)[1]


def _outcome_successors(task: Task) -> dict[str, list[str]]:
    """Per node, the distinct targets of its outcomes (failures left out), in declaration order."""
    return {nid: list(dict.fromkeys(o.to for m in n.modes.values() for g in m.groups for o in g.outcomes))
            for nid, n in task.nodes.items()}


def _outcome_order(task: Task) -> tuple[list[str], list[str] | None]:
    """The outcome graph's depth-first post-order (successors first) and its first cycle, if any."""
    succ = _outcome_successors(task)
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    post: list[str] = []
    for root in task.nodes:
        if root in state:
            continue
        path = [root]
        iters = [iter(succ[root])]
        state[root] = 1
        while iters:
            for t in iters[-1]:
                if state.get(t) == 1:
                    return post, path[path.index(t):] + [t]
                if t not in state:
                    state[t] = 1
                    path.append(t)
                    iters.append(iter(succ[t]))
                    break
            else:
                done = path.pop()
                state[done] = 2
                post.append(done)
                iters.pop()
    return post, None


def thesis_task(task: Task) -> Task:
    """The task whose finish reading is ``task``'s thesis reading (see the module docstring).

    Every group with a failure cost and a ``failure_to`` loses its ``failure_to``: its failure
    ends the task at that cost. A group without a failure cost sends its failure to the finish-copy
    of ``failure_to``, where E is the finish reading's: the thesis' derived constant. Results of
    the planners list the file's nodes only.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    Task
        ``task`` itself when no failure goes anywhere and there is no loop, else a new task.

    Raises
    ------
    vaplan.errors.PlanError
        When the outcomes form a cycle (naming it): there is no thesis reading.

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.engine.thesis import thesis_task
    >>> t = vaplan.loads_task('''
    ... name: restart
    ... start: a
    ... subtasks: {s: step}
    ... nodes:
    ...   a: {subtask: s, autonomous: {cost: 1, next: [{to: g, p: 0.5}], failure_cost: 4, failure_to: a},
    ...       manual: {cost: 3, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> vaplan.expected_cost(t, ["s"]).expected_cost    # (1 + 0.5 * 4) / 0.5: retried until it works
    6.0
    >>> vaplan.expected_cost(thesis_task(t), ["s"]).expected_cost   # 1 + 0.5 * 4: the failure ends it
    3.0
    """
    from vaplan.engine import compile_task

    def compute() -> Task:
        ct = compile_task(task)
        if not ct.cyclic and not (ct.fail_out >= 0).any():
            return task  # no failure goes anywhere and no loop: both readings agree
        return _without_costed_destinations(task)

    return task.cached("thesis_task", compute)


def _without_costed_destinations(task: Task) -> Task:
    """:func:`thesis_task` once it is known that some failure goes somewhere."""
    cycle = outcome_cycle(task)
    if cycle is not None:
        src = task.source or task.name
        raise PlanError(f"{src}: no thesis reading: the outcomes form a cycle {' -> '.join(cycle)} (Eq. 3.8 "
                        "needs an acyclic graph; the finish reading solves it)")
    derived = [g.failure_to for n in task.nodes.values() for m in n.modes.values() for g in m.groups
               if g.failure_to is not None and g.failure_cost <= 0]
    copy = _finish_copy_ids(task, derived)

    def thesis_group(g: Group) -> Group:
        if g.failure_to is None:
            return g
        if g.failure_cost > 0:
            return replace(g, failure_to=None)  # a measured constant: the failure ends there
        return replace(g, failure_to=copy[g.failure_to])  # C_F = E(failure_to) of the finish reading

    nodes = {nid: _map_groups(n, thesis_group) for nid, n in task.nodes.items()}
    for nid, cid in copy.items():
        nodes[cid] = _finish_copy(task.nodes[nid], cid, copy)
    return replace(task, nodes=MappingProxyType(nodes))


def _finish_copy_ids(task: Task, roots: list[str]) -> dict[str, str]:
    """Fresh ids for the copies of the nodes the finish reading visits from ``roots``."""
    succ = {nid: [*n.successors(), *(g.failure_to for m in n.modes.values() for g in m.groups
                                     if g.failure_to is not None)] for nid, n in task.nodes.items()}
    seen: dict[str, None] = {}
    stack = list(dict.fromkeys(roots))
    while stack:
        nid = stack.pop()
        if nid not in seen:
            seen[nid] = None
            stack.extend(t for t in succ[nid] if t not in seen)
    suffix = "~finish"
    while any(nid + suffix in task.nodes for nid in seen):
        suffix += "~"
    return {nid: nid + suffix for nid in task.nodes if nid in seen}


def _map_groups(node: Node, fn) -> Node:
    """``node`` with ``fn`` applied to every group of every mode (``node`` itself when none changes)."""
    modes = {name: replace(mode, groups=tuple(fn(g) for g in mode.groups)) for name, mode in node.modes.items()}
    if modes == dict(node.modes):
        return node
    return replace(node, modes=MappingProxyType(modes))


def _finish_copy(node: Node, cid: str, copy: dict[str, str]) -> Node:
    """The copy of ``node`` under id ``cid`` in which the finish reading prices a derived constant.

    Its outcomes and failures lead to copies, so E there is the finish reading's E (the plan applies
    to it as to the original, through the same subtask). A goal becomes a step that ends at no cost
    without reaching a goal: E is 0 as at a goal, but the pass that failed is not counted in P(goal).
    """
    if node.is_goal:
        return Node(cid, "fixed", modes=MappingProxyType({FIXED: Mode(0.0, (Group(()),))}))

    def to_copy(g: Group) -> Group:
        return replace(g, outcomes=tuple(replace(o, to=copy[o.to]) for o in g.outcomes),
                       failure_to=None if g.failure_to is None else copy[g.failure_to])

    return replace(_map_groups(node, to_copy), id=cid)


def reading(task: Task, semantics: str) -> Task:
    """The task to evaluate under ``semantics``: ``task`` (finish) or :func:`thesis_task` (thesis).

    Parameters
    ----------
    task : Task
        The task.
    semantics : {"finish", "thesis"}
        The reading.

    Returns
    -------
    Task
        The task whose finish reading is the requested one.
    """
    return thesis_task(task) if check_semantics(semantics) == THESIS else task


@dataclass(frozen=True)
class ThesisFailureCost:
    """The constant failure cost ``C_F`` of one group under the thesis reading (Eq. 3.8).

    Attributes
    ----------
    path : str
        The group's ``failure_cost`` parameter path (``nodes.track.autonomous.failure_cost``).
    failure_probability : float
        The group's failure mass ``1 - sum(p)``.
    cost : float
        ``C_F`` (``inf`` when ``failure_to``'s E is: the plan may never finish from there).
    rule : {"given", "forward", "back", "abort"}
        Where it comes from: the file's failure cost; ``E(failure_to)`` ahead of the node (the
        feedforward cost) or back (a reset or fall-back: the restart's expected cost to go); 0.
    to : str or None
        The ``failure_to`` node the constant was derived from.
    """

    path: str
    failure_probability: float
    cost: float
    rule: str
    to: str | None = None

    def to_dict(self) -> dict:
        """One entry of ``failure_costs`` in ``vaplan cost --semantics thesis --json``.

        Returns
        -------
        dict
            Keys ``path``, ``failure_probability``, ``cost`` (``null`` when infinite), ``rule``
            and ``to``.
        """
        from vaplan.engine import json_number

        return {"path": self.path, "failure_probability": self.failure_probability,
                "cost": json_number(self.cost), "rule": self.rule, "to": self.to}


def thesis_failure_costs(task: Task, autonomous: Iterable[str] = ()) -> tuple[ThesisFailureCost, ...]:
    """The constants ``C_F`` the thesis reading gives the failing groups of a plan's modes.

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str, default ()
        The plan's autonomous subtasks.

    Returns
    -------
    tuple of ThesisFailureCost
        One per group with a failure mass, of each mode the plan uses, in declaration order.

    Raises
    ------
    vaplan.errors.PlanError
        For an unknown subtask, or when the task has no thesis reading (an outcome cycle).

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.engine.thesis import thesis_failure_costs
    >>> t = vaplan.loads_task('''
    ... name: restart
    ... start: a
    ... subtasks: {s: step}
    ... nodes:
    ...   a: {subtask: s, autonomous: {cost: 1, next: [{to: b, p: 0.5}], failure_to: a},
    ...       manual: {cost: 3, next: [{to: b, p: 1}]}}
    ...   b: {fixed: {cost: 1, next: [{to: g, p: 0.5}], failure_cost: 7, failure_to: a}}
    ...   g: {goal: true}
    ... ''')
    >>> [(c.path, c.rule, c.cost) for c in thesis_failure_costs(t, ["s"])]
    [('nodes.a.autonomous.failure_cost', 'back', 13.0), ('nodes.b.fixed.failure_cost', 'given', 7.0)]
    """
    from vaplan.engine import expected_cost

    autonomous = list(autonomous)
    thesis_task(task)  # refuses a task without a thesis reading
    res = expected_cost(task, autonomous)  # the constants come from the finish reading of the plan
    E = res.nodes
    auto = set(res.autonomous)
    found: list[tuple[str, ThesisFailureCost]] = []
    for nid, node in task.nodes.items():
        name = _mode_name(node, node.subtask in auto)
        if name is None:
            continue
        mode = node.modes[name]
        for gi, g in enumerate(mode.groups):
            f = g.failure_probability
            if f <= 0.0:
                continue
            path = f"nodes.{nid}.{name}" + (f".groups[{gi}]" if mode.grouped else "") + ".failure_cost"
            if g.failure_cost > 0 or g.failure_to is None:
                c = ThesisFailureCost(path, f, g.failure_cost, "given" if g.failure_cost > 0 else "abort")
            else:
                c = ThesisFailureCost(path, f, E[g.failure_to], "back", g.failure_to)
            found.append((nid, c))
    ahead = _ahead(task, [(nid, c.to) for nid, c in found if c.to is not None])
    return tuple(replace(c, rule="forward") if (nid, c.to) in ahead else c for nid, c in found)


def _mode_name(node, autonomous: bool) -> str | None:
    """The name of the mode a plan uses at ``node`` (None at a goal)."""
    mode = node.mode_for(autonomous)
    if mode is None:
        return None
    return next(k for k, m in node.modes.items() if m is mode)


def _ahead(task: Task, failures: list[tuple[str, str]]) -> set[tuple[str, str]]:
    """The ``(node, failure_to)`` pairs of ``failures`` whose target the node's outcomes lead to,
    directly or not (a failure that goes forward); the outcome graph is acyclic."""
    post, _ = _outcome_order(task)
    rank = {nid: i for i, nid in enumerate(post)}  # successors have lower ranks
    succ = _outcome_successors(task)
    out = set()
    for nid, to in failures:
        if rank[to] >= rank[nid]:
            continue
        seen, stack = {nid}, [nid]
        while stack:
            for t in succ[stack.pop()]:
                if t == to:
                    out.add((nid, to))
                    stack = []
                    break
                if t not in seen and rank[t] > rank[to]:
                    seen.add(t)
                    stack.append(t)
    return out
