"""A plainly written expected-cost evaluator: the reference the fast engine is tested against.

Deliberately independent of :mod:`vaplan.engine._compiled` (it reads the frozen model directly and
uses nothing but dictionaries, sets and dense NumPy solves), and slow: meant for graphs of a few
hundred nodes.

Definitions (the same as the engine's, see ``docs/planners.md``)
----------------------------------------------------------------
Under a plan every non-goal node runs one mode; each outcome group ``g`` of that mode is an action
with the one-step cost ``mu + sum_o p_o c_o + f_g * failure_cost`` (``f_g = max(0, 1 - sum_o p_o)``,
the failure mass) and the transitions ``p_o`` to ``o.to`` plus ``f_g`` to ``failure_to``; without
``failure_to`` the failure mass ends the task (an abort). A goal ends it too. So the plan is a
stochastic shortest-path problem with the target "ended" (goal or abort), a Markov chain when every
mode has one group (Model III).

- A policy picks one group per node. It is *proper* from a node when, started there, the task ends
  with probability 1.
- ``E(n)`` is the minimum over the policies proper from ``n`` of the expected total cost until the
  task ends (Eq. 3.13-3.15 with the failure mass sent to ``failure_to``); ``+inf`` when no policy is
  proper from ``n`` -- even when the loop that never ends costs nothing (Storm's convention for
  ``R min=? [F target]``).
- The group a node follows is the first, in declaration order, whose value ties the minimum
  (relative ``1e-9``) among the groups that keep the task ending with probability 1; where zero-cost
  loops make that choice loop forever, the optimal proper policy found by policy iteration is kept.
- ``P(n)``, the success probability, is the probability of reaching a goal from ``n`` when every
  node follows its group.

The minimum over proper policies is attained by a stationary deterministic policy, and policy
iteration started from a proper policy (the attractor strategy of the probability-1 set) stays
proper and ends at it: a strict improvement never closes a loop that does not end, and a proper
policy ``mu`` with ``T J_mu = J_mu`` satisfies ``J_mu <= T_nu^k J_mu -> J_nu`` for every proper
``nu``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from vaplan.model import Task

__all__ = ["reference_expected_costs", "reference_values"]

REL_TIE = 1e-9


def _ties(a: float, b: float) -> bool:
    if a == b:
        return True
    d = abs(a - b)
    return d != math.inf and d <= REL_TIE * max(abs(a), abs(b))


def _actions(task: Task, auto: set[str]) -> dict[str, list[tuple[float, dict[str, float], float]]]:
    """Per non-goal node: its plan mode's groups as ``(one-step cost, {to: p}, abort mass)``."""
    out = {}
    for nid, node in task.nodes.items():
        mode = node.mode_for(node.subtask in auto)
        if mode is None:
            continue
        acts = []
        for g in mode.groups:
            trans: dict[str, float] = {}
            for o in g.outcomes:
                trans[o.to] = trans.get(o.to, 0.0) + o.p
            fail = g.failure_probability
            cost = mode.cost + sum(o.p * o.cost for o in g.outcomes) + fail * g.failure_cost
            abort = fail
            if g.failure_to is not None and fail > 0.0:
                trans[g.failure_to] = trans.get(g.failure_to, 0.0) + fail
                abort = 0.0
            acts.append((cost, {t: p for t, p in trans.items() if p > 0.0}, abort))
        out[nid] = acts
    return out


def _proper_set(task: Task, acts) -> tuple[set[str], dict[str, int]]:
    """The nodes from which some policy ends with probability 1, and such a policy (an attractor
    strategy: each node's group moves, with positive probability, closer to the end)."""
    U = set(task.nodes)
    while True:
        R = set(task.goals)
        strategy: dict[str, int] = {}
        changed = True
        while changed:
            changed = False
            for nid, options in acts.items():
                if nid in R or nid not in U:
                    continue
                for gi, (_, trans, abort) in enumerate(options):
                    if all(t in U for t in trans) and (abort > 0.0 or any(t in R for t in trans)):
                        R.add(nid)
                        strategy[nid] = gi
                        changed = True
                        break
        if R == U:
            return U, strategy
        U = R


def _evaluate(nodes: list[str], acts, policy: dict[str, int], goal_value: float, use_cost: bool) -> dict[str, float]:
    """Solve ``v = c + P v`` on ``nodes`` (a proper policy there; the rest of the values are 0 or,
    for goals, ``goal_value``) by a dense solve."""
    pos = {nid: i for i, nid in enumerate(nodes)}
    n = len(nodes)
    A = np.eye(n)
    b = np.zeros(n)
    for nid in nodes:
        i = pos[nid]
        cost, trans, _ = acts[nid][policy[nid]]
        b[i] = cost if use_cost else 0.0
        for t, p in trans.items():
            if t in pos:
                A[i, pos[t]] -= p
            elif t not in acts:  # a goal
                b[i] += p * goal_value
    x = np.linalg.solve(A, b) if n else b
    return {nid: float(x[pos[nid]]) for nid in nodes}


def reference_values(task: Task, autonomous: Iterable[str] = ()) -> tuple[dict[str, float], dict[str, float]]:
    """``(E, P)`` at every node under the plan: the expected cost until the task ends (``inf`` where
    it may never end) and the probability of reaching a goal (see the module docstring)."""
    auto = set(autonomous)
    acts = _actions(task, auto)
    U, policy = _proper_set(task, acts)
    live = [nid for nid in task.nodes if nid in U and nid in acts]
    allowed = {nid: [gi for gi, (_, trans, _) in enumerate(acts[nid]) if all(t in U for t in trans)] for nid in live}

    def q(nid: str, gi: int, E: dict[str, float]) -> float:
        cost, trans, _ = acts[nid][gi]
        return cost + sum(p * E.get(t, 0.0) for t, p in trans.items())

    while True:  # policy iteration over the proper policies
        E = _evaluate(live, acts, policy, 0.0, True)
        changed = False
        for nid in live:
            cur = q(nid, policy[nid], E)
            best = min(allowed[nid], key=lambda gi: (q(nid, gi, E), gi))
            vb = q(nid, best, E)
            if vb < cur and not _ties(vb, cur):
                policy[nid] = best
                changed = True
        if not changed:
            break
    # the tie rule: the first group tying the minimum, unless that loops forever
    tied = {}
    for nid in live:
        vals = {gi: q(nid, gi, E) for gi in allowed[nid]}
        lo = min(vals.values())
        tied[nid] = next(gi for gi in allowed[nid] if _ties(vals[gi], lo))
    if _proper_policy(task, acts, live, tied):
        policy = tied
    E_all = {nid: (0.0 if task.nodes[nid].is_goal else (E[nid] if nid in E else math.inf)) for nid in task.nodes}
    P_all = _success(task, acts, policy)
    return E_all, P_all


def _proper_policy(task: Task, acts, live: list[str], policy: dict[str, int]) -> bool:
    """Whether the chain of ``policy`` ends with probability 1 from every node of ``live``."""
    ends = set(task.goals) | {nid for nid in live if acts[nid][policy[nid]][2] > 0.0}
    preds: dict[str, set[str]] = {}
    for nid in live:
        for t in acts[nid][policy[nid]][1]:
            preds.setdefault(t, set()).add(nid)
    can_end = set(ends)
    stack = list(ends)
    while stack:
        for u in preds.get(stack.pop(), ()):
            if u not in can_end:
                can_end.add(u)
                stack.append(u)
    # every node of live reaches only nodes that can still end (all successors are in live or goals)
    return all(nid in can_end for nid in live)


def _success(task: Task, acts, policy: dict[str, int]) -> dict[str, float]:
    """P(reach a goal) under the group choice ``policy`` (nodes outside it take their first group)."""
    choice = {nid: policy.get(nid, 0) for nid in acts}
    preds: dict[str, set[str]] = {}
    for nid, gi in choice.items():
        for t in acts[nid][gi][1]:
            preds.setdefault(t, set()).add(nid)
    reach = set(task.goals)
    stack = list(reach)
    while stack:
        for u in preds.get(stack.pop(), ()):
            if u not in reach:
                reach.add(u)
                stack.append(u)
    nodes = [nid for nid in task.nodes if nid in reach and nid in acts]
    # restricted to nodes that reach a goal the chain is transient: the system is non-singular
    pos = {nid: i for i, nid in enumerate(nodes)}
    n = len(nodes)
    A = np.eye(n)
    b = np.zeros(n)
    for nid in nodes:
        i = pos[nid]
        for t, p in acts[nid][choice[nid]][1].items():
            if t in pos:
                A[i, pos[t]] -= p
            elif t not in acts:
                b[i] += p
    x = np.linalg.solve(A, b) if n else b
    return {nid: (1.0 if task.nodes[nid].is_goal else (float(x[pos[nid]]) if nid in pos else 0.0))
            for nid in task.nodes}


def reference_expected_costs(task: Task, autonomous: Iterable[str] = ()) -> dict[str, float]:
    """E(n) for every node under the plan (Eq. 3.13-3.15).

    On a graph without loops, by memoised recursion (the equations read literally); with loops, by
    :func:`reference_values`.
    """
    if task.cyclic:
        return reference_values(task, autonomous)[0]
    auto = set(autonomous)
    memo: dict[str, float] = {}

    def E(nid: str) -> float:
        if nid in memo:
            return memo[nid]
        node = task.nodes[nid]
        mode = node.mode_for(node.subtask in auto)
        if mode is None:
            value = 0.0
        else:
            options = []
            for g in mode.groups:
                fail = g.failure_probability
                after = E(g.failure_to) if g.failure_to is not None else 0.0
                options.append(sum(o.p * (o.cost + E(o.to)) for o in g.outcomes) + fail * (g.failure_cost + after))
            value = mode.cost + min(options)
        memo[nid] = value
        return value

    for nid in task.topological_order[::-1]:
        E(nid)
    return {nid: memo[nid] for nid in task.nodes}
