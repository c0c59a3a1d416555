"""Loops that never end: the checks of ``vaplan check``, on the graph alone (no numbers solved).

- A loop from which no goal and no abort can be reached under *any* plan (any mode, any group) is an
  error: every plan that reaches it never finishes.
- A loop that traps *some* plans is a warning naming one: checked on the all-manual and
  all-autonomous plans and on every plan one switch away from them (``2 K + 2`` plans).

Whether a plan may never finish is qualitative: E(n) is finite exactly at the nodes from which some
choice of groups ends the task (a goal or an abort) with probability 1 (:func:`ending_nodes`, the
engine's definition in :mod:`vaplan.engine.reference`). So these checks need only sets of node ids
and run without the engine.
"""

from __future__ import annotations

from vaplan.model._task import Task

__all__ = ["ending_nodes", "never_ending_loops", "trapped_plan"]


def _abort_possible(g) -> bool:
    return g.failure_to is None and g.failure_probability > 0.0


def never_ending_loops(task: Task) -> list[list[str]]:
    """The loops from which no goal and no abort is reachable through any mode and any group.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    list of list of str
        Each loop as its node ids (declaration order): a strongly connected part of those nodes.
    """
    preds: dict[str, set[str]] = {nid: set() for nid in task.nodes}
    ends: set[str] = set()
    for nid, node in task.nodes.items():
        if node.is_goal:
            ends.add(nid)
        for m in node.modes.values():
            for g in m.groups:
                if _abort_possible(g):
                    ends.add(nid)
                for o in g.outcomes:
                    preds[o.to].add(nid)
                if g.failure_to is not None and g.failure_probability > 0.0:
                    preds[g.failure_to].add(nid)
    can_end = set(ends)
    stack = list(ends)
    while stack:
        for u in preds[stack.pop()]:
            if u not in can_end:
                can_end.add(u)
                stack.append(u)
    trapped = [nid for nid in task.nodes if nid not in can_end]
    if not trapped:
        return []
    tset = set(trapped)
    succ = {nid: [t for t in _successors(task, nid) if t in tset] for nid in trapped}
    return [comp for comp in _sccs(trapped, succ) if len(comp) > 1 or comp[0] in succ[comp[0]]]


def _successors(task: Task, nid: str) -> list[str]:
    out = []
    for m in task.nodes[nid].modes.values():
        for g in m.groups:
            out.extend(o.to for o in g.outcomes)
            if g.failure_to is not None and g.failure_probability > 0.0:
                out.append(g.failure_to)
    return out


def _sccs(nodes: list[str], succ: dict[str, list[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative); each in declaration order."""
    pos = {nid: i for i, nid in enumerate(nodes)}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ[root]))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(succ[w])))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    u = work[-1][0]
                    low[u] = min(low[u], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    out.append(sorted(comp, key=pos.__getitem__))
    return out


def ending_nodes(task: Task, autonomous=()) -> set[str]:
    """The nodes from which, under the plan, some choice of groups ends the task with probability 1.

    E is finite exactly there (``+inf`` elsewhere): the greatest fixpoint of the attractor of the
    end (a goal, or a group's failure mass without ``failure_to``) through groups whose every
    successor stays in the set -- the probability-1 set of :mod:`vaplan.engine.reference`.

    Parameters
    ----------
    task : Task
        The task.
    autonomous : iterable of str, default ()
        The plan's autonomous subtasks (the others run manually).

    Returns
    -------
    set of str
        The ids of the nodes where the plan's E is finite.

    Examples
    --------
    >>> from vaplan.model import ending_nodes
    >>> from vaplan.testing import toy_task
    >>> sorted(ending_nodes(toy_task())) == sorted(toy_task().nodes)
    True
    """
    return _ending(task, _plan_moves(task, _all_moves(task), set(autonomous)))


#: Per node, per mode name, its groups as ``(successors with p > 0, whether the group may abort)``.
_Moves = dict[str, dict[str, list[tuple[frozenset[str], bool]]]]


def _all_moves(task: Task) -> _Moves:
    out: _Moves = {}
    for nid, node in task.nodes.items():
        out[nid] = {name: [_group_moves(g) for g in m.groups] for name, m in node.modes.items()}
    return out


def _group_moves(g) -> tuple[frozenset[str], bool]:
    fail = g.failure_probability
    succ = {o.to for o in g.outcomes if o.p > 0.0}
    if fail > 0.0 and g.failure_to is not None:
        succ.add(g.failure_to)
    return frozenset(succ), _abort_possible(g)


def _plan_moves(task: Task, moves: _Moves, auto: set[str]) -> dict[str, list[tuple[frozenset[str], bool]]]:
    """The groups of the mode each non-goal node runs under the plan."""
    out = {}
    for nid, node in task.nodes.items():
        mode = node.mode_for(node.subtask in auto)
        if mode is not None:
            out[nid] = moves[nid][next(k for k, m in node.modes.items() if m is mode)]
    return out


def _ending(task: Task, moves) -> set[str]:
    live = set(task.nodes)
    goals = [nid for nid, node in task.nodes.items() if node.is_goal]
    while True:
        ends = _attractor(goals, moves, live)
        if len(ends) == len(live):
            return live
        live = ends


def _attractor(goals: list[str], moves, live: set[str]) -> set[str]:
    """The nodes of ``live`` that reach the end with positive probability through groups staying in
    ``live`` (one worklist pass)."""
    waiting: dict[str, list[str]] = {}
    reached = {nid for nid in goals if nid in live}
    for nid, groups in moves.items():
        if nid not in live:
            continue
        for succ, abort in groups:
            if not succ <= live:
                continue
            if abort:
                reached.add(nid)
                break
            for t in succ:
                waiting.setdefault(t, []).append(nid)
    stack = list(reached)
    while stack:
        for u in waiting.get(stack.pop(), ()):
            if u not in reached:
                reached.add(u)
                stack.append(u)
    return reached


def trapped_plan(task: Task) -> tuple[tuple[str, ...], list[str]] | None:
    """A plan that may never finish, with the nodes where it is trapped.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    tuple of (tuple of str, list of str) or None
        The plan's autonomous subtasks and the nodes where it is trapped (E infinite, reachable
        from the start), or ``None`` when none of the checked plans is.
    """
    if not task.cyclic:
        return None
    moves = _all_moves(task)
    if not _may_loop_forever(task, moves):
        return None
    sw = list(task.switchable)
    candidates: list[tuple[str, ...]] = [(), tuple(sw)]
    for s in sw:
        candidates.append((s,))
        candidates.append(tuple(x for x in sw if x != s))
    for auto in dict.fromkeys(candidates):
        ends = _ending(task, _plan_moves(task, moves, set(auto)))
        if task.start in ends:
            continue
        reach = _reachable_under(task, auto)
        return auto, [nid for nid in task.nodes if nid not in ends and nid in reach]
    return None


def _may_loop_forever(task: Task, moves: _Moves) -> bool:
    """Whether some choice of mode and group at every node closes a loop that never ends: a
    non-empty set of nodes each with a group that cannot abort and stays in the set (the greatest
    such set, by removing the nodes that have none). If there is none, every plan ends with
    probability 1 from every node (a plan that never ends runs such a loop)."""
    groups: list[tuple[str, frozenset[str]]] = []  # the groups that cannot abort, with their owner
    for nid, modes in moves.items():
        for options in modes.values():
            groups.extend((nid, succ) for succ, abort in options if not abort)
    stays = [not any(task.nodes[t].is_goal for t in succ) for _, succ in groups]
    count = dict.fromkeys(moves, 0)
    users: dict[str, list[int]] = {}
    for gi, (nid, succ) in enumerate(groups):
        if stays[gi]:
            count[nid] += 1
            for t in succ:
                users.setdefault(t, []).append(gi)
    gone = [nid for nid, c in count.items() if c == 0]
    removed = set(gone)
    while gone:
        for gi in users.get(gone.pop(), ()):
            if stays[gi]:
                stays[gi] = False
                owner = groups[gi][0]
                count[owner] -= 1
                if count[owner] == 0 and owner not in removed:
                    removed.add(owner)
                    gone.append(owner)
    return len(removed) < len(count)


def _reachable_under(task: Task, auto) -> set[str]:
    """The nodes the plan can reach from the start."""
    auto = set(auto)
    seen = {task.start}
    stack = [task.start]
    while stack:
        node = task.nodes[stack.pop()]
        m = node.mode_for(node.subtask in auto)
        if m is None:
            continue
        for g in m.groups:
            for t in [o.to for o in g.outcomes] + ([g.failure_to] if g.failure_to and g.failure_probability > 0 else []):
                if t not in seen:
                    seen.add(t)
                    stack.append(t)
    return seen
