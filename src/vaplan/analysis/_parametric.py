"""Exact one-parameter analysis of task graphs with loops (cycles, ``failure_to``).

Under a plan a task with loops is a stochastic shortest-path problem (SSP): at every node the plan
fixes the mode, the node takes the outcome group that minimises E, and a choice that may loop
forever counts as E = +inf. The engine solves it for given numbers (:mod:`vaplan.engine`, its loop
solver); this module holds the *parametric* analysis that sensitivity needs on it: how E(start)
moves with one parameter, exactly, over the parameter's whole range.

The model (:class:`LoopModel`)
    Transient nodes ``0..n-1`` (goals are absorbing with E = 0). An *action* at node ``v`` is one
    (mode, group) pair: constant ``c_a = mu + sum_o p_o c_o + f_g * failure_cost`` (``f_g = 1 -
    sum_o p_o``), transitions ``p_o`` to each transient ``o.to``, and the failure mass ``f_g`` to
    ``failure_to`` (a transient node, a goal, or -- without ``failure_to`` -- the abort, which ends
    the task). A policy picks one action per node; E under it solves ``(I - P) E = c``.

Where E is finite
    A node can *finish* (reach a goal or an abort with probability 1) under some choice of actions
    iff it lies in the almost-sure region ``W`` (:func:`winning_region`) of the transition pattern
    the parameter gives inside its stretch; outside it E = +inf. Only actions whose support stays in
    ``W`` can be part of a finite-cost policy.

One parameter, exactly
    A parameter ``theta`` (a mode cost, an outcome's ``p`` or ``cost``, a ``failure_cost``) enters
    one node's actions linearly: ``c_a(theta)`` and, for a ``p``, one row of ``P`` (``+1`` at
    ``o.to``, ``-1`` at ``failure_to``). Under a fixed policy ``E(theta) = x + sigma(t) y`` with
    ``t = theta - u``, ``x = A^-1 c``, ``y = A^-1 e_i`` and the scalar Moebius function
    ``sigma(t) = t k / (1 - t h)`` (Sherman-Morrison; ``k = dc + dP.x``, ``h = dP.y``): every node's
    E is a ratio of affine functions of ``theta`` (affine for a cost parameter, ``h = 0``), with no
    pole inside the parameter's range (the support of ``P`` does not change there, so a proper
    policy stays proper). A Bellman gap ``Q_a(v) - E(v)`` times the positive ``1 - t h`` is a
    quadratic in ``t``, so the ``theta`` at which the optimal policy changes is a root of one of
    finitely many quadratics: :func:`walk` steps from root to root (parametric policy iteration),
    re-optimising at each breakpoint with the gaps' signs *just past* it (value, then first and
    second derivative), and returns ``E(start)`` as exact pieces of Moebius functions. ``E`` of a
    plan and the optimum over plans are both such piecewise functions; the plan is optimal where
    they tie.

A plan's value and the best plan at given numbers come from the engine (:func:`plan_value`,
:func:`best_plan`), which owns the one loop solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vaplan.engine import CompiledTask, evaluate_plan, ties
from vaplan.engine import kernels as K
from vaplan.model._task import missing_mass

__all__ = ["LoopModel", "build", "needs_loop_analysis", "plan_value", "best_plan", "walk", "Piece", "Moebius",
           "first_flip"]

REL = 1e-9
MAX_STEPS = 10_000


def cheaper(a: float, b: float) -> bool:
    """``a < b`` beyond the tie rule; any finite cost is cheaper than +inf (which ties nothing)."""
    if math.isinf(b):
        return a < b
    return a < b and not ties(a, b)
ABORT = -1
GOAL = -2


def _failure_to(group) -> str | None:
    return getattr(group, "failure_to", None)


def needs_loop_analysis(task) -> bool:
    """Whether ``task`` needs this module's analysis: it has a loop (:attr:`vaplan.model.Task.cyclic`)
    or a ``failure_to`` (:attr:`~vaplan.model.Task.continues_after_failure`), which the acyclic
    sensitivity and Monte Carlo kernels do not model."""
    return task.cyclic or task.continues_after_failure


@dataclass(eq=False)
class LoopModel:
    """The task as an SSP over its transient nodes (module docstring).

    Per action ``a``: ``node[a]``, ``mode[a]`` (mode name), ``group[a]``, ``sw[a]`` (index of the
    node's subtask in ``switchable`` when the node offers both modes, else -1), ``auto[a]``
    (1 for the autonomous mode), ``c[a]``, the transitions ``P[a]`` (dense row over transient
    nodes), ``goal[a]`` / ``abort[a]`` (mass absorbed), and the raw numbers to re-price them:
    ``cost[a]``, ``outs[a] = [(target, p, cost)]``, ``fail[a] = (mass, failure_cost, target)``.
    """

    ids: list[str]
    index: dict[str, int]
    start: int  # GOAL when the start is a goal
    switchable: tuple[str, ...]
    node: np.ndarray
    mode: list[str]
    group: np.ndarray
    sw: np.ndarray
    auto: np.ndarray
    c: np.ndarray
    P: np.ndarray
    goal: np.ndarray
    abort: np.ndarray
    actions_of: list[list[int]]
    where: dict[tuple[str, str, int], int] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.ids)

    def mask(self, plan: np.ndarray | None) -> np.ndarray:
        """Actions a plan allows (0/1 over ``switchable``; None: every action, the relaxation)."""
        if plan is None:
            return np.ones(len(self.node), bool)
        m = np.ones(len(self.node), bool)
        on = self.sw >= 0
        m[on] = plan[self.sw[on]] == self.auto[on]
        return m


def _target(task, index, nid):
    if nid is None:
        return ABORT
    if task.nodes[nid].kind == "goal":
        return GOAL
    return index[nid]


def build(task, values: dict | None = None) -> LoopModel:
    """The :class:`LoopModel` of ``task`` (every number as in the file)."""
    from vaplan.model import AUTONOMOUS

    ids = [nid for nid, nd in task.nodes.items() if nd.kind != "goal"]
    index = {nid: i for i, nid in enumerate(ids)}
    sw_pos = {s: i for i, s in enumerate(task.switchable)}
    n = len(ids)
    rows_node: list[int] = []
    rows_mode: list[str] = []
    rows_group: list[int] = []
    rows_sw: list[int] = []
    rows_auto: list[int] = []
    c, P, goal, abort = [], [], [], []
    actions_of: list[list[int]] = [[] for _ in range(n)]
    where = {}
    for nid in ids:
        node = task.nodes[nid]
        v = index[nid]
        for mname, mode in node.modes.items():
            for gi, g in enumerate(mode.groups):
                row = np.zeros(n)
                const = mode.cost
                psum = 0.0
                gmass = 0.0
                for o in g.outcomes:
                    psum += o.p
                    const += o.p * o.cost
                    t = _target(task, index, o.to)
                    if t == GOAL:
                        gmass += o.p
                    else:
                        row[t] += o.p
                f = missing_mass(psum)
                const += f * g.failure_cost
                ft = _target(task, index, _failure_to(g))
                am = 0.0
                if ft == ABORT:
                    am = f
                elif ft == GOAL:
                    gmass += f
                else:
                    row[ft] += f
                a = len(rows_node)
                where[(nid, mname, gi)] = a
                actions_of[v].append(a)
                rows_node.append(v)
                rows_mode.append(mname)
                rows_group.append(gi)
                rows_sw.append(sw_pos[node.subtask] if node.switchable else -1)
                rows_auto.append(1 if mname == AUTONOMOUS else 0)
                c.append(const)
                P.append(row)
                goal.append(gmass)
                abort.append(am)
    start = GOAL if task.nodes[task.start].kind == "goal" else index[task.start]
    return LoopModel(ids, index, start, tuple(task.switchable), np.asarray(rows_node, np.int64), rows_mode,
                     np.asarray(rows_group, np.int64), np.asarray(rows_sw, np.int64),
                     np.asarray(rows_auto, np.int64), np.asarray(c, float),
                     np.asarray(P, float).reshape(len(c), n), np.asarray(goal, float), np.asarray(abort, float),
                     actions_of, where)


# -- finite-cost region and policy iteration -----------------------------------------------------

def winning_region(loop_model: LoopModel, allowed: np.ndarray, support: np.ndarray | None = None,
                   exits: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Nodes that can finish with probability 1 using ``allowed`` actions (``support``: the
    transition pattern to use, default ``P > 0``; ``exits``: the actions that end the trial with
    positive probability there, default ``goal + abort > 0``), and the actions that stay inside
    (bool pair)."""
    n = loop_model.n
    sup = (loop_model.P > 0) if support is None else support
    exits = ((loop_model.goal + loop_model.abort) > 0) if exits is None else exits
    inside = np.ones(n, bool)
    while True:
        ok = allowed & ~np.any(sup & ~inside[None, :], axis=1)
        reach = np.zeros(n, bool)
        frontier = ok & exits
        reach[loop_model.node[frontier]] = True
        changed = True
        while changed:
            hit = ok & ~reach[loop_model.node] & np.any(sup & reach[None, :], axis=1)
            changed = bool(hit.any())
            reach[loop_model.node[hit]] = True
        if np.array_equal(reach, inside):
            return inside, ok & inside[loop_model.node]
        inside = reach


def proper_policy(loop_model: LoopModel, W: np.ndarray, ok: np.ndarray, support: np.ndarray | None = None,
                  exits: np.ndarray | None = None) -> np.ndarray:
    """A proper policy on ``W`` (action per node, -1 outside): each node takes an action that
    reaches an exit or an earlier-placed node with positive probability (an attractor order);
    ``support`` and ``exits`` as :func:`winning_region`."""
    sup = (loop_model.P > 0) if support is None else support
    pol = np.full(loop_model.n, -1, np.int64)
    placed = np.zeros(loop_model.n, bool)
    exits = ((loop_model.goal + loop_model.abort) > 0) if exits is None else exits
    frontier = ok & exits
    for a in np.flatnonzero(frontier):
        v = loop_model.node[a]
        if not placed[v]:
            placed[v] = True
            pol[v] = a
    while True:
        hit = np.flatnonzero(ok & ~placed[loop_model.node] & np.any(sup & placed[None, :], axis=1))
        if hit.size == 0:
            break
        for a in hit:
            v = loop_model.node[a]
            if not placed[v]:
                placed[v] = True
                pol[v] = a
    return pol


# -- one parameter ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Derivative:
    """How one parameter moves the actions it enters: ``dc[a]`` and ``dP[a]`` (rows over transient
    nodes; what a row gains, the action's goal and abort mass lose); ``acts`` the actions it enters."""

    acts: np.ndarray
    dc: np.ndarray
    dP: np.ndarray
    node: int


def derivative(loop_model: LoopModel, task, kind: str, nid: str, mode: str, group: int | None, outcome: int | None) -> Derivative:
    """The :class:`Derivative` of one parameter (``kind`` as :mod:`vaplan.analysis._params`)."""
    node = task.nodes[nid]
    md = node.modes[mode]
    groups = range(len(md.groups)) if group is None else [group]
    acts, dc, dP = [], [], []
    for gi in groups:
        a = loop_model.where[(nid, mode, gi)]
        g = md.groups[gi]
        row = np.zeros(loop_model.n)
        if kind == "cost":
            d = 1.0
        elif kind == "failure_cost":
            d = g.failure_probability
        elif kind == "outcome_cost":
            d = g.outcomes[outcome].p
        else:  # p: the failure mass absorbs the move
            o = g.outcomes[outcome]
            d = o.cost - g.failure_cost
            t = _target(task, loop_model.index, o.to)
            if t >= 0:
                row[t] += 1.0
            ft = _target(task, loop_model.index, _failure_to(g))
            if ft >= 0:
                row[ft] -= 1.0
        acts.append(a)
        dc.append(d)
        dP.append(row)
    return Derivative(np.asarray(acts, np.int64), np.asarray(dc), np.asarray(dP).reshape(len(acts), loop_model.n),
                      loop_model.index[nid])


@dataclass(frozen=True)
class Moebius:
    """``f(theta) = (a0 + a1 t) / (1 + d1 t)``, ``t = theta - base``; ``inf`` when the policy does not
    finish (``finite=False``)."""

    base: float
    a0: float
    a1: float
    d1: float
    finite: bool = True

    def __call__(self, theta: float) -> float:
        if not self.finite:
            return math.inf
        t = theta - self.base
        den = 1.0 + self.d1 * t
        if den <= 0.0:
            return math.inf
        return (self.a0 + self.a1 * t) / den

    def local(self, at: float) -> tuple[float, float, float, float]:
        """Numerator and denominator coefficients in ``tau = theta - at``."""
        dt = at - self.base
        return self.a0 + self.a1 * dt, self.a1, 1.0 + self.d1 * dt, self.d1


@dataclass(frozen=True)
class Piece:
    """``E(start)`` on ``[lo, hi]`` (in walk order: ``lo`` is where the walk entered)."""

    lo: float
    hi: float
    f: Moebius
    policy: tuple[int, ...]


def _patched(loop_model: LoopModel, der: Derivative, t: float):
    """Costs, transient transitions and the actions that can end the trial with the parameter moved
    by ``t``: what the parameter moves into the transient rows comes out of (or goes into) the
    goal and abort mass, so an action can start or stop ending the trial (a p moving off 1)."""
    c = loop_model.c.copy()
    P = loop_model.P.copy()
    c[der.acts] += t * der.dc
    P[der.acts] += t * der.dP
    ending = loop_model.goal + loop_model.abort
    ending[der.acts] -= t * der.dP.sum(axis=1)
    return c, P, ending > 0


def _sign_after(n0: float, n1: float, n2: float, s: float, scale: float) -> int:
    """Sign of ``n0 + n1 t + n2 t^2`` just past ``t = 0`` in direction ``s``, ties as 0."""
    tol = REL * scale
    if abs(n0) > tol:
        return 1 if n0 > 0 else -1
    if abs(n1) > tol * 1e-3:
        return 1 if s * n1 > 0 else -1
    if abs(n2) > tol * 1e-6:
        return 1 if n2 > 0 else -1
    return 0


class _Walker:
    """Parametric policy iteration in one parameter (module docstring)."""

    def __init__(self, loop_model: LoopModel, der: Derivative, theta0: float, allowed: np.ndarray, support: np.ndarray,
                 exits: np.ndarray | None = None):
        self.loop_model = loop_model
        self.der = der
        self.theta0 = theta0
        self.W, self.ok = winning_region(loop_model, allowed, support, exits)
        self.okidx = np.flatnonzero(self.ok)
        self.support = support
        self.dc = np.zeros(len(loop_model.node))
        self.dP = np.zeros_like(loop_model.P)
        self.dc[der.acts] = der.dc
        self.dP[der.acts] = der.dP
        self.widx = np.flatnonzero(self.W)

    def _system(self, pol: np.ndarray, theta: float):
        loop_model = self.loop_model
        t = theta - self.theta0
        idx = self.widx
        acts = pol[idx]
        c = loop_model.c[acts] + t * self.dc[acts]
        P = loop_model.P[np.ix_(acts, idx)] + t * self.dP[np.ix_(acts, idx)]
        return idx, acts, c, P

    def expand(self, pol: np.ndarray, base: float):
        """``x``, ``y``, ``k``, ``h`` of ``pol`` at ``theta = base`` (full-length vectors)."""
        loop_model = self.loop_model
        idx, acts, c, P = self._system(pol, base)
        A = np.eye(idx.size) - P
        i = self.der.node
        ei = (idx == i).astype(float)
        sol = np.linalg.solve(A, np.column_stack([c, ei]))
        x = np.zeros(loop_model.n)
        y = np.zeros(loop_model.n)
        x[idx] = sol[:, 0]
        y[idx] = sol[:, 1]
        ai = pol[i] if self.W[i] else -1
        if ai >= 0 and np.any(self.der.acts == ai):
            dP = self.dP[ai]
            k = self.dc[ai] + dP @ x
            h = dP @ y
        else:
            k = h = 0.0
        return x, y, float(k), float(h)

    def gaps(self, pol: np.ndarray, base: float, x, y, k, h):
        """Quadratic numerators (n0, n1, n2) in ``t = theta - base`` of every allowed action's gap,
        and a value scale per action."""
        loop_model = self.loop_model
        a = self.okidx
        t0 = base - self.theta0
        v = loop_model.node[a]
        Pa = loop_model.P[a] + t0 * self.dP[a]
        ca = loop_model.c[a] + t0 * self.dc[a]
        alpha0 = ca + Pa @ x - x[v]
        alpha1 = Pa @ y - y[v]
        gamma = self.dc[a] + self.dP[a] @ x
        delta = self.dP[a] @ y
        n0 = alpha0
        n1 = gamma - alpha0 * h + alpha1 * k
        n2 = delta * k - gamma * h
        scale = np.maximum(1.0, np.abs(x[v]))
        return a, v, n0, n1, n2, scale


def _roots(n0: float, n1: float, n2: float) -> list[float]:
    """Real roots of ``n0 + n1 t + n2 t^2`` (numerically stable form)."""
    big = max(abs(n0), abs(n1), abs(n2))
    if big == 0.0:
        return []
    if abs(n2) <= 1e-14 * big:
        return [] if abs(n1) <= 1e-14 * big else [-n0 / n1]
    disc = n1 * n1 - 4.0 * n2 * n0
    if disc < 0:
        if disc > -1e-12 * n1 * n1:
            return [-n1 / (2.0 * n2)]
        return []
    sq = math.sqrt(disc)
    q = -0.5 * (n1 + math.copysign(sq, n1))
    out = [q / n2]
    if q != 0.0:
        out.append(n0 / q)
    return sorted(out)


def walk(loop_model: LoopModel, der: Derivative, theta0: float, s: float, bound: float, *,
         plan: np.ndarray | None, support_at: float) -> list[Piece]:
    """E(start) as exact Moebius pieces from ``theta0`` towards ``bound`` (direction ``s``) when the
    plan fixes the modes (``plan=None``: the relaxation, every mode free).

    ``support_at`` is a ``theta`` strictly inside the open stretch (the transition pattern there
    is that of the whole stretch). A stretch where the start cannot finish is one infinite piece.
    """
    allowed = loop_model.mask(plan)
    c, P, exits = _patched(loop_model, der, support_at - theta0)
    support = P > 0
    wk = _Walker(loop_model, der, theta0, allowed, support, exits)
    start = loop_model.start
    if start == GOAL:
        return [Piece(theta0, bound, Moebius(theta0, 0.0, 0.0, 0.0), ())]
    if not wk.W[start]:
        return [Piece(theta0, bound, Moebius(theta0, math.inf, 0.0, 0.0, finite=False), ())]
    # a proper policy, then optimal just past theta0; the expansion base is an interior point
    pol = proper_policy(loop_model, wk.W, wk.ok, support, exits)
    pieces: list[Piece] = []
    u = theta0
    for _ in range(MAX_STEPS):
        rest = abs(bound - u) if math.isfinite(bound) else math.inf
        if rest <= 0.0:
            break
        inner = u + s * (0.5 * rest if math.isfinite(rest) else max(1.0, abs(u)))
        pol = _improve_from(wk, pol, u, inner, s)
        x, y, k, h = wk.expand(pol, inner)
        brk = _first_break_from(wk, pol, u, inner, s, bound)
        xs, ys = x[start], y[start]
        f = Moebius(inner, xs, ys * k - xs * h, -h)
        pieces.append(Piece(u, bound if brk is None else brk, f, tuple(int(p) for p in pol)))
        if brk is None:
            break
        u = brk
    return pieces


def _gap_poly_at(wk: _Walker, pol, inner: float, at: float):
    """Gap numerators re-centred at ``t = at - inner`` (so ``tau = theta - at``)."""
    x, y, k, h = wk.expand(pol, inner)
    a, v, n0, n1, n2, scale = wk.gaps(pol, inner, x, y, k, h)
    d = at - inner
    m0 = n0 + n1 * d + n2 * d * d
    m1 = n1 + 2.0 * n2 * d
    return a, v, m0, m1, n2, scale


def _improve_from(wk: _Walker, pol, u: float, inner: float, s: float):
    for _ in range(MAX_STEPS):
        a, v, m0, m1, m2, scale = _gap_poly_at(wk, pol, inner, u)
        best: dict[int, tuple] = {}
        for j in range(a.shape[0]):
            if pol[v[j]] == a[j]:
                continue
            if _sign_after(m0[j], m1[j], m2[j], s, scale[j]) < 0:
                key = (m0[j] / scale[j], s * m1[j] / scale[j], m2[j] / scale[j])
                if v[j] not in best or key < best[v[j]][0]:
                    best[v[j]] = (key, a[j])
        if not best:
            return pol
        for vv, (_, aa) in best.items():
            pol[vv] = aa
    raise RuntimeError("parametric policy iteration did not converge")  # pragma: no cover


def _first_break_from(wk: _Walker, pol, u: float, inner: float, s: float, bound: float):
    a, v, m0, m1, m2, scale = _gap_poly_at(wk, pol, inner, u)
    span = abs(bound - u) if math.isfinite(bound) else math.inf
    best = math.inf
    for j in range(a.shape[0]):
        if pol[v[j]] == a[j]:
            continue
        for r in _roots(m0[j], m1[j], m2[j]):
            tr = s * r
            # a root at the range's end is the pole of a choice that stops finishing there (the
            # gap times a vanishing denominator), not a change of choice
            edge = span - 1e-9 * max(1.0, span) if math.isfinite(span) else math.inf
            if not (0.0 < tr < edge) or tr >= best:
                continue
            if tr <= 1e-12 * max(1.0, abs(u)):
                continue
            d1 = m1[j] + 2.0 * m2[j] * r
            if _sign_after(0.0, d1, m2[j], s, scale[j]) < 0:
                best = tr
    return None if math.isinf(best) else u + s * best


def first_flip(pieces_a: list[Piece], pieces_b: list[Piece], s: float, theta0: float, bound: float):
    """Walking from ``theta0`` in direction ``s``: the first ``theta`` past which ``B < A`` (not
    tied), or past which ``A`` is infinite; ``None`` if neither happens before ``bound``.

    Returns ``(theta, kind)`` with ``kind`` ``"flip"`` or ``"infinite"``.
    """
    cuts = sorted({p.hi for p in pieces_a} | {p.hi for p in pieces_b} | {theta0, bound}, key=lambda z: s * z)
    cuts = [z for z in cuts if s * (z - theta0) >= 0 and (z == bound or s * (bound - z) >= 0)]

    def at(pieces, z):
        for p in pieces:
            if s * (p.hi - z) >= 0:
                return p
        return pieces[-1]

    for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
        if hi == lo:
            continue
        mid_probe = lo + (hi - lo) / 2 if math.isfinite(hi) else lo + s * max(1.0, abs(lo))
        pa, pb = at(pieces_a, mid_probe), at(pieces_b, mid_probe)
        if not pa.f.finite:
            return lo, "infinite"
        if not pb.f.finite:
            continue
        # numerator of B - A in tau = theta - lo (denominators > 0 inside)
        A0, A1, B0a, B1a = pa.f.local(lo)
        C0, C1, D0, D1 = pb.f.local(lo)
        q0 = C0 * B0a - A0 * D0
        q1 = C0 * B1a + C1 * B0a - A0 * D1 - A1 * D0
        q2 = C1 * B1a - A1 * D1
        span = (hi - lo) * s if math.isfinite(hi) else math.inf
        pts = [0.0] + [s * r for r in _roots(q0, q1, q2) if 0.0 < s * r < span] + [span]
        pts = sorted(set(pts))
        for t0, t1 in zip(pts[:-1], pts[1:], strict=True):
            tm = t0 + (t1 - t0) / 2 if math.isfinite(t1) else t0 + max(1.0, abs(lo) + t0)
            z = lo + s * tm
            va, vb = pa.f(z), pb.f(z)
            if cheaper(vb, va):
                return lo + s * t0, "flip"
    return None


# -- parameters by key path ------------------------------------------------------------------------

@dataclass(frozen=True)
class LoopParam:
    """Where a parameter key path sits: ``kind`` (cost, failure_cost, outcome_cost, p), node id,
    mode name, group index (None for a mode cost: it enters every group), outcome index."""

    path: str
    kind: str
    node: str
    mode: str
    group: int | None
    outcome: int | None


def loop_params(task) -> dict[str, LoopParam]:
    """Every parameter key path of ``task`` (the paths :meth:`vaplan.model.Task.parameters` names)."""
    out: dict[str, LoopParam] = {}
    for nid, node in task.nodes.items():
        if node.kind == "goal":
            continue
        for name, mode in node.modes.items():
            base = f"nodes.{nid}.{name}"
            out[f"{base}.cost"] = LoopParam(f"{base}.cost", "cost", nid, name, None, None)
            for gi, g in enumerate(mode.groups):
                gbase = f"{base}.groups[{gi}]" if getattr(mode, "grouped", False) else base
                for oi, _ in enumerate(g.outcomes):
                    for key, kind in (("p", "p"), ("cost", "outcome_cost")):
                        path = f"{gbase}.next[{oi}].{key}"
                        out[path] = LoopParam(path, kind, nid, name, gi, oi)
                path = f"{gbase}.failure_cost"
                out[path] = LoopParam(path, "failure_cost", nid, name, gi, None)
    return out


def param_range(task, par: LoopParam, value: float) -> tuple[float, float]:
    """The format's range of a parameter moving alone (a ``p``: up to ``1 - sum`` of the others)."""
    if par.kind == "p":
        g = task.nodes[par.node].modes[par.mode].groups[par.group]
        others = sum(o.p for i, o in enumerate(g.outcomes) if i != par.outcome)
        return 0.0, max(value, 1.0 - others)
    return 0.0, math.inf


#: With subtasks labelling several nodes the exact loop analysis walks every plan: up to 2^K.
MAX_ENUMERATED = 16


def all_plans(k: int):
    """Every 0/1 plan vector over ``k`` switchable subtasks (refused above :data:`MAX_ENUMERATED`)."""
    if k > MAX_ENUMERATED:
        from vaplan.errors import PlanError

        raise PlanError(f"{k} switchable subtasks labelling several nodes of a task with loops: the exact "
                        f"analysis walks every plan, at most 2^{MAX_ENUMERATED}")
    for bits in range(1 << k):
        yield np.array([(bits >> j) & 1 for j in range(k)], np.int8)


def interval_end(task, loop_model: LoopModel, par: LoopParam, value: float, plan: np.ndarray, s: float, bound: float,
                 repeated: bool):
    """How far ``par`` moves from ``value`` in direction ``s`` (towards ``bound``) while ``plan``
    stays optimal. Returns ``(end, flipped, stops_finishing)``: ``flipped`` when another plan
    becomes cheaper there, ``stops_finishing`` when the plan's E becomes +inf there."""
    if bound == value:
        return value, False, False
    der = derivative(loop_model, task, par.kind, par.node, par.mode, par.group, par.outcome)
    inside = value + s * (0.5 * abs(bound - value) if math.isfinite(bound) else 1.0)
    A = walk(loop_model, der, value, s, bound, plan=plan, support_at=inside)
    if not A[0].f.finite:
        return value, True, True
    R = walk(loop_model, der, value, s, bound, plan=None, support_at=inside)
    hit = first_flip(A, R, s, value, bound)
    if hit is not None and repeated:
        # the relaxation is only a lower bound when a subtask labels several nodes: the plans
        best = None
        for q in all_plans(len(loop_model.switchable)):
            if np.array_equal(q, plan):
                continue
            B = walk(loop_model, der, value, s, bound, plan=q, support_at=inside)
            h = first_flip(A, B, s, value, bound)
            if h is not None and (best is None or s * (h[0] - best[0]) < 0):
                best = h
        infinite = next((p.lo for p in A if not p.f.finite), None)
        if infinite is not None and (best is None or s * (infinite - best[0]) < 0):
            best = (infinite, "infinite")
        hit = best
    if hit is not None:
        return hit[0], True, hit[1] == "infinite"
    last = A[-1].f
    if math.isfinite(bound):
        t = bound - last.base
        den = 1.0 + last.d1 * t
        if den <= 1e-12 * (1.0 + abs(last.d1 * t)):
            return bound, False, True
    return bound, False, False


def plan_value(compiled: CompiledTask, plan: np.ndarray) -> tuple[float, float]:
    """``(E(start), P(goal))`` of a plan (the engine's loop solver)."""
    E, P = evaluate_plan(compiled, plan)
    return float(E[compiled.start]), float(P[compiled.start])


def relaxed_value(compiled: CompiledTask) -> float:
    """E(start) of the per-node relaxation: every switchable node takes its cheaper mode."""
    E, _, _ = K.loop_relaxed(compiled, np.full(len(compiled.switchable), -1, np.int8))
    return float(E[compiled.start])


def best_plan(compiled: CompiledTask, repeated: bool) -> np.ndarray | None:
    """An optimal plan (0/1 over ``switchable``), ``None`` when no plan finishes. Without repeated
    subtasks the relaxation's choice at each switchable node (manual where it does not matter);
    with them, the cheapest of all plans (the first in binary order on ties)."""
    k = len(compiled.switchable)
    if not repeated:
        E, choice, _ = K.loop_relaxed(compiled, np.full(k, -1, np.int8))
        if not math.isfinite(E[compiled.start]):
            return None
        plan = np.zeros(k, np.int8)
        sw = np.flatnonzero(compiled.switch >= 0)
        plan[compiled.switch[sw]] = choice[sw]
        return plan
    best, best_e = None, math.inf
    for q in all_plans(k):
        e, _ = plan_value(compiled, q)
        if cheaper(e, best_e):
            best, best_e = q, e
    return best
