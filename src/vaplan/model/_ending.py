"""Loops that never end: the checks of ``vaplan check``.

- A loop from which no goal and no abort can be reached under *any* plan (any mode, any group) is an
  error: every plan that reaches it never finishes.
- A loop that traps *some* plans is a warning naming one: checked on the all-manual and
  all-autonomous plans and on every plan one switch away from them (``2 K + 2`` plans), each by the
  engine (E(start) infinite = the plan may never finish).
"""

from __future__ import annotations

from vaplan.model import Task

__all__ = ["never_ending_loops", "trapped_plan"]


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
    from vaplan.engine import expected_cost

    sw = list(task.switchable)
    candidates: list[tuple[str, ...]] = [(), tuple(sw)]
    for s in sw:
        candidates.append((s,))
        candidates.append(tuple(x for x in sw if x != s))
    seen = set()
    for auto in candidates:
        if auto in seen:
            continue
        seen.add(auto)
        res = expected_cost(task, auto)
        if res.finishes:
            continue
        where = [nid for nid, v in res.nodes.items() if v == float("inf") and _reachable_under(task, auto, nid)]
        return auto, where
    return None


def _reachable_under(task: Task, auto, target: str) -> bool:
    auto = set(auto)
    seen = {task.start}
    stack = [task.start]
    while stack:
        nid = stack.pop()
        if nid == target:
            return True
        node = task.nodes[nid]
        m = node.mode_for(node.subtask in auto)
        if m is None:
            continue
        for g in m.groups:
            for t in [o.to for o in g.outcomes] + ([g.failure_to] if g.failure_to and g.failure_probability > 0 else []):
                if t not in seen:
                    seen.add(t)
                    stack.append(t)
    return False
