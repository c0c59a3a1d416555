"""Loops that never end: the checks of ``vaplan check`` and the refusal of every other command, on
the graph alone (no numbers solved).

- A loop from which no goal and no abort can be reached under *any* plan (any mode, any group) is an
  error: every plan that reaches it never finishes.
- A loop that traps *some* plans is a warning naming the class of plans it traps
  (:func:`trapping_loops`): a :class:`Trap` is a loop (a closed set of nodes from which no goal and
  no abort is reachable, listed alone: the nodes that lead into it are not part of it) and the modes
  that close it -- every plan running those subtasks in those modes never leaves the loop once
  there, whatever it does elsewhere. With at most :data:`ENUMERATE_MAX` switchable subtasks every
  plan is searched (so every trapped plan is in a reported class); with more, the all-manual and
  all-autonomous plans, every plan one switch away from them (``2 K + 2``), and, for every strongly
  connected part of the graph whose nodes carry at most :data:`ENUMERATE_MAX` switchable subtasks,
  every assignment of those subtasks (the others all manual, then all autonomous).
- On a task with modes of its own the same search runs over modes plans (each node running the
  mode :func:`vaplan.model.resolve` gives it): a class is a loop and, per subtask with nodes in it,
  the choices under which they all stay inside (a subtask every choice keeps inside is left out);
  the example is a ``--plan``. Up to :data:`PLANS_MAX` plans every plan is searched, so every plan
  the ladder or the optimum can produce is covered; past it the lowest and highest plans, every plan
  one choice away from either, and each strongly connected part's assignments (up to
  :data:`PLANS_MAX`) with the others at their lowest, then at their highest choice.

Whether a plan may never finish is qualitative: E(n) is finite exactly at the nodes from which some
choice of groups ends the task (a goal or an abort) with probability 1 (:func:`ending_nodes`, the
engine's definition in :mod:`vaplan.engine.reference`). So these checks need only sets of node ids
and run without the engine.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

from vaplan.errors import TaskFormatError
from vaplan.model._task import AUTONOMOUS, MANUAL, Task

__all__ = ["ending_nodes", "never_ending_loops", "refuse_never_ending_loops", "trapped_plan", "trapping_loops",
           "Trap", "ENUMERATE_MAX", "PLANS_MAX"]

#: Switchable subtasks up to which every plan (or, past it, every assignment of one strongly
#: connected part's subtasks) is searched for traps.
ENUMERATE_MAX = 8


@dataclass(frozen=True)
class Trap:
    """A loop some plans never leave, and the plans it traps.

    Attributes
    ----------
    modes : tuple of (str, str)
        ``(subtask, mode)`` pairs that close the loop: a plan running each of these subtasks in its
        mode never leaves the loop once there (other subtasks do not matter). On a task with modes
        of its own a subtask may appear with several modes: any of them closes the loop.
    loop : tuple of str
        The loop's nodes (declaration order): a closed set without a goal or an abort.
    example : tuple of str
        The autonomous subtasks of one such plan that reaches the loop (so it may never finish; of
        the plans searched, one with the fewest).
    plan : tuple of (str, str)
        On a task with modes of its own: that plan as ``(subtask, mode)`` for every subtask with a
        choice (of the plans searched, one with the fewest subtasks above their lowest choice);
        empty on a two-mode task.
    """

    modes: tuple[tuple[str, str], ...]
    loop: tuple[str, ...]
    example: tuple[str, ...]
    plan: tuple[tuple[str, str], ...] = ()

    def describe(self, max_nodes: int = 8) -> str:
        """One line, e.g. ``plans running b autonomously never leave the loop a, b once there
        (e.g. autonomous=[a, b] may never finish)``; on a task with modes of its own, e.g.
        ``plans running b assisted/autonomous never leave the loop a, b once there (e.g. --plan
        a=manual,b=assisted may never finish)``."""
        nodes = ", ".join(self.loop[:max_nodes]) + (", ..." if len(self.loop) > max_nodes else "")
        if self.plan:
            by_sub: dict[str, list[str]] = {}
            for s, m in self.modes:
                by_sub.setdefault(s, []).append(m)
            parts = [f"{s} {'/'.join(ms)}" for s, ms in by_sub.items()]
            closes = f"plans running {' and '.join(parts)}" if parts else "every plan reaching it"
            return (f"{closes} never leave the loop {nodes} once there "
                    f"(e.g. --plan {','.join(f'{s}={m}' for s, m in self.plan)} may never finish)")
        by_mode: dict[str, list[str]] = {}
        for s, m in self.modes:
            by_mode.setdefault(m, []).append(s)
        parts = [f"{', '.join(subs)} {'autonomously' if m == AUTONOMOUS else 'manually'}"
                 for m, subs in sorted(by_mode.items())]
        nodes = ", ".join(self.loop[:max_nodes]) + (", ..." if len(self.loop) > max_nodes else "")
        return (f"plans running {' and '.join(parts)} never leave the loop {nodes} once there "
                f"(e.g. autonomous=[{', '.join(self.example)}] may never finish)")




def _arrays(task: Task):
    """The task's flat arrays when a fast reader (JSON, npz, unpickling) made it, else ``None``: the
    checks then run on them in compiled code, for the common answer, instead of on a million Node
    objects built for the purpose."""
    fast = task._cache.get("fast_arrays")
    return None if fast is None else fast.arrays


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
    a = _arrays(task)
    if a is not None:
        from vaplan.model import _fastkernels as K

        if K.can_end(a.kind, a.node_m0, a.mode_g0, a.group_o0, a.out_to, a.group_to, a.group_fail).all():
            return []  # the usual answer, without building a Node object per node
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
    out: list[str] = []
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
    task = task.two_mode  # a task with modes of its own: the plans --autonomous names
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


def refuse_never_ending_loops(task: Task, *, source: str | None = None) -> None:
    """Raise :class:`~vaplan.errors.TaskFormatError` when ``task`` has a loop that no plan leaves.

    The one error every command gives for such a file (``vaplan check`` and the commands that plan
    or run it alike), naming the loop's nodes and, as its place, the first of them.

    Parameters
    ----------
    task : Task
        The task.
    source : str, optional
        The file it came from (named in the message).
    """
    loops = never_ending_loops(task)
    if loops:
        nodes = loops[0]
        raise TaskFormatError(f"a loop that no plan ever leaves (no goal or abort reachable): {', '.join(nodes)}",
                              source=source, place=f"nodes.{nodes[0]}")


def _plan_graph(task: Task, auto: frozenset[str]):
    """Under the plan: each node's successors (every group of its mode) and the nodes that end."""
    return _graph_under(task, {nid: node.mode_for(node.subtask in auto) for nid, node in task.nodes.items()
                               if not node.is_goal})


def _graph_under(task: Task, run: dict):
    """Each node's successors (every group of the Mode ``run[nid]`` it runs) and the nodes that end
    (goals, and nodes whose mode may abort)."""
    succ: dict[str, list[str]] = {}
    ends: set[str] = set()
    for nid, node in task.nodes.items():
        succ[nid] = []
        if node.is_goal:
            ends.add(nid)
            continue
        m = run.get(nid)
        for g in m.groups if m is not None else ():
            if _abort_possible(g):
                ends.add(nid)
            succ[nid].extend(o.to for o in g.outcomes)
            if g.failure_to is not None and g.failure_probability > 0.0:
                succ[nid].append(g.failure_to)
    return succ, ends


def _bottom_loops(task: Task, succ: dict[str, list[str]], ends: set[str]):
    """The loops a plan (its graph ``succ``, its ending nodes ``ends``) is trapped in: the bottom
    strongly connected parts of the nodes it reaches from the start and cannot end from, with each
    doomed node's successors among them."""
    preds: dict[str, list[str]] = {nid: [] for nid in task.nodes}
    for u, ts in succ.items():
        for t in ts:
            preds[t].append(u)
    can_end, stack = set(ends), list(ends)
    while stack:
        for u in preds[stack.pop()]:
            if u not in can_end:
                can_end.add(u)
                stack.append(u)
    reach = _reach(task.start, succ)
    doomed = [nid for nid in task.nodes if nid in reach and nid not in can_end]
    if not doomed:
        return []
    dset = set(doomed)
    inner = {nid: [t for t in succ[nid] if t in dset] for nid in doomed}
    comps = _sccs(doomed, inner)
    where = {nid: k for k, comp in enumerate(comps) for nid in comp}
    # a part that leads into another is not a loop the plan stays in
    return [comp for k, comp in enumerate(comps) if all(where[t] == k for nid in comp for t in inner[nid])]


def _reach(start: str, succ: dict[str, list[str]]) -> set[str]:
    seen, stack = {start}, [start]
    while stack:
        for t in succ[stack.pop()]:
            if t not in seen:
                seen.add(t)
                stack.append(t)
    return seen


def _stays(task: Task, nid: str, mode: str, inside: set[str]) -> bool:
    """Whether every group of the node's mode stays inside ``inside`` (no abort, no way out)."""
    for g in task.nodes[nid].modes[mode].groups:
        if _abort_possible(g) or any(o.to not in inside for o in g.outcomes):
            return False
        if g.failure_to is not None and g.failure_probability > 0.0 and g.failure_to not in inside:
            return False
    return True


def _traps_of(task: Task, auto: frozenset[str]) -> list[Trap]:
    """The loops the plan ``auto`` is trapped in (reachable from the start), each with its class."""
    example = tuple(s for s in task.switchable if s in auto)
    out = []
    for comp in _bottom_loops(task, *_plan_graph(task, auto)):
        inside = set(comp)
        pinned = []
        for s in task.switchable:
            at = [nid for nid in comp if task.nodes[nid].subtask == s and task.nodes[nid].switchable]
            if not at:
                continue
            other = MANUAL if s in auto else AUTONOMOUS
            if not all(_stays(task, nid, other, inside) for nid in at):
                pinned.append((s, AUTONOMOUS if s in auto else MANUAL))
        out.append(Trap(tuple(pinned), tuple(comp), example))
    return out


def _candidates(task: Task) -> list[frozenset[str]]:
    sw = list(task.switchable)
    if len(sw) <= ENUMERATE_MAX:  # every plan
        return [frozenset(s for s, on in zip(sw, bits, strict=True) if on)
                for bits in product((False, True), repeat=len(sw))]
    plans: list[frozenset[str]] = [frozenset(), frozenset(sw)]
    for s in sw:
        plans.append(frozenset((s,)))
        plans.append(frozenset(x for x in sw if x != s))
    everything: dict[str, list[str]] = {nid: _successors(task, nid) for nid in task.nodes}
    for comp in _sccs(list(task.nodes), everything):
        subs: list[str] = []
        for n in comp:
            sub = task.nodes[n].subtask
            if task.nodes[n].switchable and sub is not None and sub not in subs:
                subs.append(sub)
        if not subs or len(subs) > ENUMERATE_MAX:
            continue
        rest = [x for x in sw if x not in subs]
        for bits in product((False, True), repeat=len(subs)):
            chosen = {s for s, on in zip(subs, bits, strict=True) if on}
            plans.append(frozenset(chosen))
            plans.append(frozenset(chosen | set(rest)))
    return list(dict.fromkeys(plans))


def trapping_loops(task: Task) -> list[Trap]:
    """The loops that trap some plans, each with the class of plans it traps (module docstring).

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    list of Trap
        One per (loop, modes) found, ordered by the loop's first node; empty on an acyclic task or
        when every searched plan finishes.

    Examples
    --------
    >>> import vaplan
    >>> t = vaplan.loads_task('''
    ... name: trap
    ... start: a
    ... subtasks: {P1: pick, P2: place}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {next: [{to: b, p: 1}]}, manual: {cost: 5, next: [{to: b, p: 1}]}}
    ...   b: {subtask: P2, autonomous: {next: [{to: a, p: 1}]}, manual: {cost: 2, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> from vaplan.model import trapping_loops
    >>> [trap.describe() for trap in trapping_loops(t)]
    ['plans running P2 autonomously never leave the loop a, b once there (e.g. autonomous=[P2] may never finish)']
    """
    if task.multimode:
        return _modes_trapping_loops(task) if task.cyclic else []
    if not task.cyclic:
        return []
    a = _arrays(task)
    if a is not None:
        from vaplan.model import _fastkernels as K

        if not K.may_loop_forever(a.kind, a.node_m0, a.mode_g0, a.group_o0, a.out_to, a.out_p, a.group_to,
                                  a.group_fail):
            return []  # as _may_loop_forever below, on the arrays
    moves = _all_moves(task)
    if not _may_loop_forever(task, moves):
        return []
    found: dict[tuple, Trap] = {}
    for auto in _candidates(task):
        traps = _traps_of(task, auto)
        if not traps or task.start in _ending(task, _plan_moves(task, moves, set(auto))):
            continue
        for trap in traps:  # the example with the fewest autonomous subtasks
            key = (trap.loop, trap.modes)
            if key not in found or len(trap.example) < len(found[key].example):
                found[key] = trap
    pos = {nid: i for i, nid in enumerate(task.nodes)}
    return sorted(found.values(), key=lambda t: (pos[t.loop[0]], t.modes))


def trapped_plan(task: Task) -> tuple[tuple[str, ...], list[str]] | None:
    """A plan that may never finish, with the loop it is trapped in (see :func:`trapping_loops`).

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    tuple of (tuple of str, list of str) or None
        The plan's autonomous subtasks and the nodes of the loop it is trapped in, or ``None`` when
        none of the searched plans is.
    """
    traps = trapping_loops(task)
    return (traps[0].example, list(traps[0].loop)) if traps else None


# -- tasks with modes of their own: the same search over modes plans -----------------------------------
#: On a task with modes of its own, every plan of the product of the subtasks' choices is searched up
#: to this many plans (as many as :data:`ENUMERATE_MAX` two-mode subtasks have).
PLANS_MAX = 2 ** ENUMERATE_MAX


def _modes_candidates(task: Task, ch) -> list[tuple[tuple[str, str], ...]]:
    """The modes plans searched (module docstring): every plan up to :data:`PLANS_MAX`; past it the
    lowest and the highest plan, every plan one subtask's choice away from either, and for every
    strongly connected part whose subtasks have at most :data:`PLANS_MAX` assignments, each of those
    with the other subtasks at their lowest, then at their highest choice."""
    subs = list(ch)
    deg = task.modes
    n_plans = 1
    for s in subs:
        n_plans *= len(ch[s])
    if n_plans <= PLANS_MAX:
        return [tuple(zip(subs, combo, strict=True)) for combo in product(*(ch[s] for s in subs))]
    low = {s: min(ch[s], key=lambda m: deg[m]) for s in subs}  # min/max: the first declared on ties
    high = {s: max(ch[s], key=lambda m: (deg[m], -list(task.modes).index(m))) for s in subs}
    plans: list[dict[str, str]] = [dict(low), dict(high)]
    for base in (low, high):
        for s in subs:
            for m in ch[s]:
                plans.append({**base, s: m})
    everything: dict[str, list[str]] = {nid: _successors(task, nid) for nid in task.nodes}
    for comp in _sccs(list(task.nodes), everything):
        part: list[str] = []
        for n in comp:
            sub = task.nodes[n].subtask
            if sub is not None and sub in ch and sub not in part:
                part.append(sub)
        size = 1
        for s in part:
            size *= len(ch[s])
        if not part or size > PLANS_MAX:
            continue
        for combo in product(*(ch[s] for s in part)):
            for base in (low, high):
                plans.append({**base, **dict(zip(part, combo, strict=True))})
    return list(dict.fromkeys(tuple((s, p[s]) for s in subs) for p in plans))


def _modes_node_modes(task: Task, plan: dict[str, str]) -> dict[str, str]:
    """The mode each non-goal node runs under the modes plan (the nearest-degree rule)."""
    from vaplan.model._modes import lowest_mode, resolve

    low = lowest_mode(task)
    return {nid: resolve(task, node, plan.get(node.subtask or "", low))
            for nid, node in task.nodes.items() if not node.is_goal}


def _modes_traps_of(task: Task, plan: dict[str, str], ch, moves: _Moves) -> list[Trap]:
    """As :func:`_traps_of` for a modes plan: a subtask is in a trap's class with the choices under
    which all of its nodes in the loop stay inside it (left out when every choice does)."""
    from vaplan.model._modes import plan_autonomous, resolve

    run = _modes_node_modes(task, plan)
    if task.start in _ending(task, {nid: moves[nid][m] for nid, m in run.items()}):
        return []
    plan_t = tuple((s, plan[s]) for s in ch)
    example = plan_autonomous(task, dict(plan_t))
    out = []
    for comp in _bottom_loops(task, *_graph_under(task, {nid: task.nodes[nid].modes[m] for nid, m in run.items()})):
        inside = set(comp)
        pinned: list[tuple[str, str]] = []
        for s in ch:
            at = [nid for nid in comp if task.nodes[nid].subtask == s and len(task.nodes[nid].modes) > 1]
            if not at:
                continue
            stay = [m for m in ch[s] if all(_stays(task, nid, resolve(task, task.nodes[nid], m), inside) for nid in at)]
            if len(stay) < len(ch[s]):
                pinned.extend((s, m) for m in stay)
        out.append(Trap(tuple(pinned), tuple(comp), example, plan_t))
    return out


def _modes_trapping_loops(task: Task) -> list[Trap]:
    """:func:`trapping_loops` on a task with modes of its own: the plans of
    :func:`_modes_candidates`; each example the searched plan of the class with the fewest subtasks
    above their lowest choice (then the first searched)."""
    from vaplan.model._modes import choices

    moves = _all_moves(task)
    if not _may_loop_forever(task, moves):
        return []
    ch = choices(task)
    low = {s: min(ch[s], key=lambda m: task.modes[m]) for s in ch}
    found: dict[tuple, tuple[int, Trap]] = {}
    for plan_t in _modes_candidates(task, ch):
        plan = dict(plan_t)
        raised = sum(plan[s] != low[s] for s in ch)
        for trap in _modes_traps_of(task, plan, ch, moves):
            key = (trap.loop, trap.modes)
            if key not in found or raised < found[key][0]:
                found[key] = (raised, trap)
    pos = {nid: i for i, nid in enumerate(task.nodes)}
    return sorted((t for _, t in found.values()), key=lambda t: (pos[t.loop[0]], t.modes))
