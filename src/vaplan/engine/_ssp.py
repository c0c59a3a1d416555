"""The loop solver: E and P of a plan on a task graph with loops (a stochastic shortest-path problem).

Under a plan the task is an absorbing Markov chain when every mode has one group (Model III), else a
stochastic shortest-path problem whose actions are the groups (Models I/II). The definitions are those
of :mod:`vaplan.engine.reference`; this module computes them exactly, fast:

1. The graph's loop structure (:func:`loop_structure`, once per compiled task, for every plan): its
   strongly connected components over every mode and group (Tarjan), in topological order,
   successors first (as Storm's topological solver orders them). A component of one node is a step
   of the acyclic sweep (a retry in place, a self-loop of probability ``r``, divides by ``1 - r``);
   one of up to :data:`DENSE_MAX` nodes is solved densely (Gaussian elimination with partial
   pivoting); a bigger one is cut at a few re-entry nodes ``F`` (the most entered, e.g. the start that
   restarts return to), which splits it into components of those two kinds, so every value there is
   affine in ``x_F``: one sweep gives the coefficients, an ``|F| x |F|`` solve ``x_F`` (restarts to
   the start: ``E = a / (1 - b)`` on the graph cut at the start), one more pass the values. A
   component that :data:`F_MAX` cuts do not break up is solved by a sparse LU (SciPy). A plan's
   chain uses a subset of the graph's edges, so one structure serves every plan (and the optimum's
   relaxation).
2. :func:`proper_set`: the nodes from which some group choice ends (goal or abort) with probability 1
   (the greatest fixpoint of an attractor computation, linear time per round), with an attractor
   strategy, which is proper. Elsewhere E is ``+inf``.
3. With several groups: policy iteration from the proper strategy, switching a node only when another
   group is cheaper beyond the tie rule (so it stays proper and ends at the optimum over proper
   policies), then the tie rule (the first group tying the minimum) where it keeps the chain proper.
4. P (reach a goal) by the same chain solver, with E when the caller asks for it, and on the nodes
   that can reach a goal where the task may never end.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from vaplan.engine._compiled import CompiledTask
from vaplan.engine._jit import kernel
from vaplan.engine._kernels import ties
from vaplan.errors import PlanError
from vaplan.model._task import PROB_TOL

__all__ = ["evaluate", "evaluate_full", "relaxed", "proper_set", "solve_chain", "loop_structure", "LoopStructure",
           "DENSE_MAX", "F_MAX"]

#: Components up to this many nodes are solved densely.
DENSE_MAX = 192
#: At most this many re-entry nodes are cut in a bigger component before the sparse LU takes over.
F_MAX = 16

# unit kinds of a LoopStructure
RUN, DENSE, CUT, SPARSE = 0, 1, 2, 3


class LoopStructure(NamedTuple):
    """The strongly connected components of a task graph (every mode and group), as solve units.

    ``order`` lists the nodes unit by unit in processing order (successors' units first); unit ``u``
    covers ``order[unit_ptr[u]:unit_ptr[u+1]]`` and is a run of one-node components (``RUN``), a
    component solved densely (``DENSE``), one cut at its re-entry nodes ``cut_nodes[cut_ptr[u]:
    cut_ptr[u+1]]`` into the sub-units ``sub_ptr[u]:sub_ptr[u+1]`` (``CUT``; each a ``RUN`` or
    ``DENSE`` over ``order[sub_lo:sub_hi]``), or one left to the sparse LU (``SPARSE``). ``pos`` is
    each node's position in ``order``.
    """

    order: np.ndarray
    pos: np.ndarray
    unit_kind: np.ndarray
    unit_ptr: np.ndarray
    cut_ptr: np.ndarray
    cut_nodes: np.ndarray
    sub_ptr: np.ndarray
    sub_kind: np.ndarray
    sub_lo: np.ndarray
    sub_hi: np.ndarray


@kernel
def plan_modes(mode_auto, mode_man, switch, plan):
    """The mode each node runs under the plan (``-1`` at goals)."""
    n = mode_auto.shape[0]
    out = np.empty(n, np.int64)
    for i in range(n):
        s = switch[i]
        out[i] = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
    return out


@kernel
def _abort_mass(g, group_o0, out_p, fail_out):
    """The probability that group ``g`` ends the task by failing (its failure has no ``failure_to``)."""
    if fail_out[g] >= 0:
        return 0.0
    s = 0.0
    for o in range(group_o0[g], group_o0[g + 1]):
        s += out_p[o]
    m = 1.0 - s
    return m if m > PROB_TOL else 0.0


# -- the loop structure ----------------------------------------------------------------------------

@kernel
def _successors(mode_auto, mode_man, mode_g0, group_o0, out_to):
    """Every node's successors through any mode and group (CSR; duplicates kept)."""
    n = mode_auto.shape[0]
    ptr = np.zeros(n + 1, np.int64)
    for i in range(n):
        for which in range(2):
            m = mode_auto[i] if which == 0 else mode_man[i]
            if m < 0 or (which == 1 and m == mode_auto[i]):
                continue
            ptr[i + 1] += group_o0[mode_g0[m + 1]] - group_o0[mode_g0[m]]
    for i in range(n):
        ptr[i + 1] += ptr[i]
    succ = np.empty(ptr[n], np.int64)
    for i in range(n):
        k = ptr[i]
        for which in range(2):
            m = mode_auto[i] if which == 0 else mode_man[i]
            if m < 0 or (which == 1 and m == mode_auto[i]):
                continue
            for o in range(group_o0[mode_g0[m]], group_o0[mode_g0[m + 1]]):
                succ[k] = out_to[o]
                k += 1
    return ptr, succ


@kernel
def _sccs(roots, succ_ptr, succ, member, cut, comp_nodes, comp_ptr, idx, low, onst, stk, cs_node, cs_ptr):
    """Tarjan's strongly connected components of the graph restricted to ``member`` nodes, edges into
    ``cut`` nodes left out, from ``roots``; emitted successors first into ``comp_nodes`` (CSR
    ``comp_ptr``). Returns their number. ``idx`` must be ``-1`` on the members; it is left set."""
    counter = 0
    sp = 0
    nc = 0
    w_out = 0
    comp_ptr[0] = 0
    for r in range(roots.shape[0]):
        root = roots[r]
        if idx[root] >= 0:
            continue
        idx[root] = counter
        low[root] = counter
        counter += 1
        stk[sp] = root
        sp += 1
        onst[root] = 1
        top = 0
        cs_node[0] = root
        cs_ptr[0] = succ_ptr[root]
        while top >= 0:
            v = cs_node[top]
            e = cs_ptr[top]
            if e < succ_ptr[v + 1]:
                cs_ptr[top] = e + 1
                w = succ[e]
                if member[w] == 0 or cut[w] == 1:
                    continue
                if idx[w] < 0:
                    idx[w] = counter
                    low[w] = counter
                    counter += 1
                    stk[sp] = w
                    sp += 1
                    onst[w] = 1
                    top += 1
                    cs_node[top] = w
                    cs_ptr[top] = succ_ptr[w]
                elif onst[w] == 1 and idx[w] < low[v]:
                    low[v] = idx[w]
            else:
                top -= 1
                if top >= 0:
                    u = cs_node[top]
                    if low[v] < low[u]:
                        low[u] = low[v]
                if low[v] == idx[v]:
                    while True:
                        sp -= 1
                        x = stk[sp]
                        onst[x] = 0
                        comp_nodes[w_out] = x
                        w_out += 1
                        if x == v:
                            break
                    nc += 1
                    comp_ptr[nc] = w_out
    return nc


@kernel
def _build_structure(succ_ptr, succ, dense_max, f_max):
    """The arrays of a :class:`LoopStructure` (see :func:`loop_structure`)."""
    n = succ_ptr.shape[0] - 1
    roots = np.arange(n)  # in evaluation order: an acyclic part comes out in that order
    member = np.ones(n, np.int8)
    cut = np.zeros(n, np.int8)
    comp_nodes = np.empty(n, np.int64)
    comp_ptr = np.empty(n + 1, np.int64)
    idx = np.full(n, -1, np.int64)
    low = np.empty(n, np.int64)
    onst = np.zeros(n, np.int8)
    stk = np.empty(n, np.int64)
    cs_node = np.empty(n, np.int64)
    cs_ptr = np.empty(n, np.int64)
    nc = _sccs(roots, succ_ptr, succ, member, cut, comp_nodes, comp_ptr, idx, low, onst, stk, cs_node, cs_ptr)
    order = np.empty(n, np.int64)
    unit_kind = np.empty(n + 1, np.int64)
    unit_ptr = np.zeros(n + 2, np.int64)
    cut_ptr = np.zeros(n + 2, np.int64)
    cut_nodes = np.empty(n, np.int64)
    sub_ptr = np.zeros(n + 2, np.int64)
    sub_kind = np.empty(n, np.int64)
    sub_lo = np.empty(n, np.int64)
    sub_hi = np.empty(n, np.int64)
    nu = 0
    nq = 0  # nodes placed
    ncut = 0
    nsub = 0
    member[:] = 0
    sub_nodes = np.empty(n, np.int64)
    sub_cptr = np.empty(n + 1, np.int64)
    for k in range(nc):
        c0, c1 = comp_ptr[k], comp_ptr[k + 1]
        s = c1 - c0
        comp = comp_nodes[c0:c1]
        kind = RUN if s == 1 else DENSE
        nf = 0
        if s > dense_max:  # cut the most entered nodes until the rest falls apart into small components
            comp = np.sort(comp)
            for j in range(s):
                member[comp[j]] = 1
            local = np.empty(n, np.int64)
            for j in range(s):
                local[comp[j]] = j
            indeg = np.zeros(s, np.int64)
            for j in range(s):
                v = comp[j]
                for e in range(succ_ptr[v], succ_ptr[v + 1]):
                    w = succ[e]
                    if w != v and member[w] == 1:
                        indeg[local[w]] += 1
            kind = SPARSE
            nsc = 0
            while True:
                for j in range(s):
                    idx[comp[j]] = -1
                nsc = _sccs(comp, succ_ptr, succ, member, cut, sub_nodes, sub_cptr, idx, low, onst, stk, cs_node,
                            cs_ptr)
                largest = 0
                for q in range(nsc):
                    if sub_cptr[q + 1] - sub_cptr[q] > sub_cptr[largest + 1] - sub_cptr[largest]:
                        largest = q
                if sub_cptr[largest + 1] - sub_cptr[largest] <= dense_max:
                    kind = CUT
                    break
                if nf >= f_max:
                    break
                best = -1
                for j in range(sub_cptr[largest], sub_cptr[largest + 1]):
                    v = sub_nodes[j]
                    if cut[v] == 0 and (best < 0 or indeg[local[v]] > indeg[local[best]]):
                        best = v
                cut[best] = 1
                cut_nodes[ncut + nf] = best
                nf += 1
            for j in range(s):
                member[comp[j]] = 0
            for j in range(nf):
                cut[cut_nodes[ncut + j]] = 0
            if kind == CUT:
                ncut += nf
                for q in range(nsc):  # the sub-units: runs of one-node components, and small components
                    a, b = sub_cptr[q], sub_cptr[q + 1]
                    if b - a == 1 and nsub > sub_ptr[nu] and sub_kind[nsub - 1] == RUN:
                        sub_hi[nsub - 1] = nq + b
                    else:
                        sub_kind[nsub] = RUN if b - a == 1 else DENSE
                        sub_lo[nsub] = nq + a
                        sub_hi[nsub] = nq + b
                        nsub += 1
                comp = sub_nodes[:s]
        for j in range(s):
            order[nq] = comp[j]
            nq += 1
        if kind == RUN and nu > 0 and unit_kind[nu - 1] == RUN:
            unit_ptr[nu] = nq
            continue
        unit_kind[nu] = kind
        nu += 1
        unit_ptr[nu] = nq
        cut_ptr[nu] = ncut
        sub_ptr[nu] = nsub
    pos = np.empty(n, np.int64)
    for q in range(n):
        pos[order[q]] = q
    return (order, pos, unit_kind[:nu].copy(), unit_ptr[:nu + 1].copy(), cut_ptr[:nu + 1].copy(),
            cut_nodes[:ncut].copy(), sub_ptr[:nu + 1].copy(), sub_kind[:nsub].copy(), sub_lo[:nsub].copy(),
            sub_hi[:nsub].copy())


def loop_structure(ct: CompiledTask, *, dense_max: int = DENSE_MAX, f_max: int = F_MAX) -> LoopStructure:
    """The solve units of ``ct``'s graph (:class:`LoopStructure`); :attr:`CompiledTask.loops` caches
    the one with the default limits.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    dense_max : int, default DENSE_MAX
        Components up to this size are solved densely.
    f_max : int, default F_MAX
        Re-entry nodes cut in a bigger component at most (then the sparse LU).

    Returns
    -------
    LoopStructure
    """
    ptr, succ = _successors(ct.mode_auto, ct.mode_man, ct.mode_g0, ct.group_o0, ct.out_to)
    return LoopStructure(*_build_structure(ptr, succ, dense_max, f_max))


@kernel
def out_predecessors(n, out_to):
    """Per node, the outcomes (of any mode and group) that lead to it (CSR ``ptr``, outcome indices)."""
    ptr = np.zeros(n + 1, np.int64)
    for o in range(out_to.shape[0]):
        ptr[out_to[o] + 1] += 1
    for i in range(n):
        ptr[i + 1] += ptr[i]
    pred = np.empty(ptr[n], np.int64)
    fill = ptr[:n].copy()
    for o in range(out_to.shape[0]):
        t = out_to[o]
        pred[fill[t]] = o
        fill[t] += 1
    return ptr, pred


# -- the proper set --------------------------------------------------------------------------------

@kernel
def proper_set(modes, mode_g0, group_o0, out_to, out_p, fail_out, pred_ptr, pred_out, out_group, inU, strategy):
    """Mark in ``inU`` the nodes from which some group choice ends with probability 1 and put such a
    choice (an attractor strategy) in ``strategy`` (group index per node, ``-1`` at goals and outside).

    Prob1E: repeat ``R = attractor(end)`` using only groups whose successors all lie in ``U``, then
    ``U = R``, until stable. ``pred_ptr``/``pred_out`` list the outcomes into each node
    (:func:`out_predecessors`), ``out_group`` the group of each outcome."""
    n = modes.shape[0]
    n_groups = group_o0.shape[0] - 1
    gnode = np.full(n_groups, -1, np.int64)  # the node whose plan mode owns group g
    for i in range(n):
        m = modes[i]
        if m >= 0:
            for g in range(mode_g0[m], mode_g0[m + 1]):
                gnode[g] = i
    abort = np.zeros(n_groups, np.int8)
    for g in range(n_groups):
        if gnode[g] >= 0 and _abort_mass(g, group_o0, out_p, fail_out) > 0.0:
            abort[g] = 1
    for i in range(n):
        inU[i] = 1
    bad = np.zeros(n_groups, np.int64)  # successors outside U
    hit = np.zeros(n_groups, np.int8)
    inR = np.zeros(n, np.int8)
    queue = np.empty(n, np.int64)
    while True:
        for g in range(n_groups):
            bad[g] = 0
            hit[g] = 0
            if gnode[g] >= 0:
                for o in range(group_o0[g], group_o0[g + 1]):
                    if out_p[o] > 0.0 and inU[out_to[o]] == 0:
                        bad[g] += 1
        head = 0
        tail = 0
        for i in range(n):
            inR[i] = 0
            strategy[i] = -1
            if inU[i] == 0:
                continue
            m = modes[i]
            if m < 0:
                inR[i] = 1
                queue[tail] = i
                tail += 1
                continue
            for g in range(mode_g0[m], mode_g0[m + 1]):
                if bad[g] == 0 and abort[g] == 1:
                    inR[i] = 1
                    strategy[i] = g
                    queue[tail] = i
                    tail += 1
                    break
        while head < tail:
            t = queue[head]
            head += 1
            for q in range(pred_ptr[t], pred_ptr[t + 1]):
                o = pred_out[q]
                if out_p[o] <= 0.0:
                    continue
                g = out_group[o]
                u = gnode[g]
                if u < 0 or inR[u] == 1 or inU[u] == 0 or bad[g] != 0 or hit[g] == 1:
                    continue
                hit[g] = 1
                # the first (lowest-index) group of u reaching R decides u's strategy
                inR[u] = 1
                strategy[u] = g
                queue[tail] = u
                tail += 1
        same = True
        for i in range(n):
            if inU[i] == 1 and inR[i] == 0:
                inU[i] = 0
                same = False
        if same:
            return


@kernel
def chain_ends(st, modes, gsel, group_o0, out_to, out_p, fail_out, ce):
    """Whether from every node the chain of ``gsel`` reaches an end (a goal, or an abort: a failure
    mass without ``failure_to``) with positive probability; ``ce`` (int8, zero) marks the nodes that
    do. Unit by unit of ``st`` (successors first), repeating a unit with loops until nothing changes.
    For single-group modes this is the proper set: the chain ends with probability 1 from every node
    exactly when this holds."""
    nu = st.unit_kind.shape[0]
    left = 0
    for u in range(nu):
        nodes = st.order[st.unit_ptr[u]:st.unit_ptr[u + 1]]
        while True:
            changed = False
            left = 0
            for j in range(nodes.shape[0]):
                v = nodes[j]
                if ce[v] == 1:
                    continue
                if modes[v] < 0:
                    ce[v] = 1
                    changed = True
                    continue
                g = gsel[v]
                psum = 0.0
                hit = False
                for o in range(group_o0[g], group_o0[g + 1]):
                    p = out_p[o]
                    if p > 0.0:
                        psum += p
                        if ce[out_to[o]] == 1:
                            hit = True
                if hit or (fail_out[g] < 0 and 1.0 - psum > PROB_TOL):
                    ce[v] = 1
                    changed = True
                else:
                    left += 1
            if left == 0 or not changed or st.unit_kind[u] == RUN:
                break
        if left > 0:
            return False
    return True


# -- solving a chain unit by unit -------------------------------------------------------------------

@kernel
def _gauss(M, B):
    """Solve ``M X = B`` in place (``B`` becomes ``X``) by Gaussian elimination with partial pivoting;
    ``False`` when a pivot is zero (singular)."""
    s = M.shape[0]
    R = B.shape[1]
    for k in range(s):
        piv = k
        big = abs(M[k, k])
        for i in range(k + 1, s):
            a = abs(M[i, k])
            if a > big:
                big = a
                piv = i
        if not big > 0.0:
            return False
        if piv != k:
            for j in range(k, s):
                tmp = M[k, j]
                M[k, j] = M[piv, j]
                M[piv, j] = tmp
            for r in range(R):
                tmp = B[k, r]
                B[k, r] = B[piv, r]
                B[piv, r] = tmp
        d = M[k, k]
        for i in range(k + 1, s):
            f = M[i, k] / d
            if f != 0.0:
                for j in range(k + 1, s):
                    M[i, j] -= f * M[k, j]
                for r in range(R):
                    B[i, r] -= f * B[k, r]
    for k in range(s - 1, -1, -1):
        for r in range(R):
            x = B[k, r]
            for j in range(k + 1, s):
                x -= M[k, j] * B[j, r]
            B[k, r] = x / M[k, k]
    return True


@kernel(inline="always")
def _node_rhs(v, gsel, cvec, group_o0, out_to, out_p, W, C, R, acc, loc, use_loc):
    """Node ``v``'s equation over the rows of ``W``: ``acc[:C]`` its constants plus ``p W[w, :C]`` per
    outcome, ``acc[C:R]`` the cut nodes' coefficients (``W``'s rows are solved values with zero
    coefficients, unit rows for the cut nodes); with ``use_loc`` edges to nodes marked in ``loc`` (the
    current dense block) are left to the caller. Returns the self-loop probability (left out)."""
    for r in range(C):
        acc[r] = cvec[v, r]
    for r in range(C, R):
        acc[r] = 0.0
    self_p = 0.0
    g = gsel[v]
    for o in range(group_o0[g], group_o0[g + 1]):
        p = out_p[o]
        if p <= 0.0:
            continue
        w = out_to[o]
        if w == v:
            self_p += p
        elif not (use_loc and loc[w] >= 0):
            row = W[w]
            for r in range(R):
                acc[r] += p * row[r]
    return self_p


@kernel
def _run(nodes, gsel, cvec, group_o0, out_to, out_p, active, W, C, R, acc, loc, fidx, FA):
    """One-node components in order: each from its solved successors (a self-loop divides by
    ``1 - p_self``); a cut node's row goes to ``FA`` instead (its ``W`` row stays the unit row).
    ``False`` when a node only loops on itself."""
    for j in range(nodes.shape[0]):
        v = nodes[j]
        if active[v] == 0:
            continue
        self_p = _node_rhs(v, gsel, cvec, group_o0, out_to, out_p, W, C, R, acc, loc, False)
        d = 1.0 - self_p
        if not d > 0.0:
            return False
        f = fidx[v]
        row = FA[f] if f >= 0 else W[v]
        if self_p == 0.0:
            for r in range(R):
                row[r] = acc[r]
        else:
            for r in range(R):
                row[r] = acc[r] / d
    return True


@kernel
def _dense(nodes, gsel, cvec, group_o0, out_to, out_p, active, W, C, R, acc, loc):
    """The active nodes of one component by a dense solve into their ``W`` rows; ``False`` when
    singular. ``loc`` is ``-1`` everywhere (and again on return)."""
    s = 0
    for j in range(nodes.shape[0]):
        v = nodes[j]
        if active[v] == 1:
            loc[v] = s
            s += 1
    if s == 0:
        return True
    M = np.zeros((s, s))
    B = np.empty((s, R))
    who = np.empty(s, np.int64)
    for j in range(nodes.shape[0]):
        v = nodes[j]
        i = loc[v]
        if i < 0:
            continue
        who[i] = v
        M[i, i] += 1.0
        _node_rhs(v, gsel, cvec, group_o0, out_to, out_p, W, C, R, acc, loc, True)
        for r in range(R):
            B[i, r] = acc[r]
        g = gsel[v]
        for o in range(group_o0[g], group_o0[g + 1]):
            p = out_p[o]
            w = out_to[o]
            if p > 0.0 and loc[w] >= 0:
                M[i, loc[w]] -= p
    ok = _gauss(M, B)
    for i in range(s):
        v = who[i]
        loc[v] = -1
        if ok:
            for r in range(R):
                W[v, r] = B[i, r]
    return ok


@kernel
def _cut(u, st, gsel, cvec, group_o0, out_to, out_p, active, W, C, acc, loc, fidx):
    """A component cut at its re-entry nodes ``F``: every value is affine in ``x_F``; the sweep over the
    sub-units gives each node's row (values and ``x_F`` coefficients), an ``|F| x |F|`` solve ``x_F``,
    one more pass the values. ``False`` when singular."""
    lo, hi = st.unit_ptr[u], st.unit_ptr[u + 1]
    nf = 0
    for q in range(st.cut_ptr[u], st.cut_ptr[u + 1]):
        f = st.cut_nodes[q]
        if active[f] == 1:
            fidx[f] = nf
            nf += 1
    R = C + nf
    FA = np.empty((nf, R))
    for q in range(st.cut_ptr[u], st.cut_ptr[u + 1]):
        f = st.cut_nodes[q]
        if fidx[f] >= 0:
            for r in range(R):
                W[f, r] = 0.0
            W[f, C + fidx[f]] = 1.0
    ok = True
    for su in range(st.sub_ptr[u], st.sub_ptr[u + 1]):
        nodes = st.order[st.sub_lo[su]:st.sub_hi[su]]
        if st.sub_kind[su] == RUN:
            ok = _run(nodes, gsel, cvec, group_o0, out_to, out_p, active, W, C, R, acc, loc, fidx, FA)
        else:
            ok = _dense(nodes, gsel, cvec, group_o0, out_to, out_p, active, W, C, R, acc, loc)
        if not ok:
            break
    X = np.zeros((nf, C))
    if ok and nf > 0:
        MF = np.eye(nf)
        for j in range(nf):
            for c in range(C):
                X[j, c] = FA[j, c]
            for jj in range(nf):
                MF[j, jj] -= FA[j, C + jj]
        ok = _gauss(MF, X)
    for q in range(lo, hi):
        v = st.order[q]
        if active[v] == 0:
            continue
        row = W[v]
        f = fidx[v]
        for c in range(C):
            if f >= 0:
                row[c] = X[f, c]
            else:
                x = row[c]
                for j in range(nf):
                    x += row[C + j] * X[j, c]
                row[c] = x
        for r in range(C, R):
            row[r] = 0.0
    for q in range(st.cut_ptr[u], st.cut_ptr[u + 1]):
        fidx[st.cut_nodes[q]] = -1
    return ok


@kernel
def solve_units(u0, st, gsel, cvec, group_o0, out_to, out_p, active, W, C, loc, fidx):
    """Solve ``v_i = c_i + sum_o p_o v_{o.to}`` on the ``active`` nodes (each following group ``gsel[i]``)
    unit by unit of the structure ``st`` from unit ``u0``, in place in the first ``C`` columns of the
    work rows ``W`` (N x R, the inactive nodes' values given, the other columns zero: room for the cut
    nodes' coefficients); ``cvec`` (N x C) holds the constants. Returns ``(status, unit)``: 0 done, 1
    the ``SPARSE`` unit ``unit`` is the caller's (resume after it), 2 singular in ``unit``."""
    acc = np.empty(W.shape[1])
    none = np.empty((0, C))
    nu = st.unit_kind.shape[0]
    for u in range(u0, nu):
        kind = st.unit_kind[u]
        nodes = st.order[st.unit_ptr[u]:st.unit_ptr[u + 1]]
        if kind == RUN:
            ok = _run(nodes, gsel, cvec, group_o0, out_to, out_p, active, W, C, C, acc, loc, fidx, none)
        elif kind == DENSE:
            ok = _dense(nodes, gsel, cvec, group_o0, out_to, out_p, active, W, C, C, acc, loc)
        elif kind == CUT:
            ok = _cut(u, st, gsel, cvec, group_o0, out_to, out_p, active, W, C, acc, loc, fidx)
        else:
            return 1, u
        if not ok:
            return 2, u
    return 0, nu


def solve_chain(gsel: np.ndarray, cvec: np.ndarray, ct: CompiledTask, active: np.ndarray, val: np.ndarray, *,
                structure: LoopStructure | None = None) -> None:
    """Solve ``v_i = c_i + sum_o p_o v_{o.to}`` for the ``active`` nodes (each following group
    ``gsel[i]``; the chain must leave the active set with probability 1), in place in ``val`` (N x C:
    ``C`` value columns solved at once, e.g. E and P), whose other rows are the given values of the
    inactive nodes; ``cvec`` (N x C) holds the constants. Unit by unit of ``structure`` (default
    ``ct.loops``), the sparse LU for units no cuts break up.

    Raises
    ------
    vaplan.errors.PlanError
        When the chain is numerically singular.
    """
    st = ct.loops if structure is None else structure
    g = np.where(gsel >= 0, gsel, 0).astype(np.int64)
    n, C = val.shape
    cuts = np.diff(st.cut_ptr)
    W = np.zeros((n, C + int(cuts.max(initial=0))))
    W[:, :C] = val
    loc = np.full(n, -1, np.int64)
    fidx = np.full(n, -1, np.int64)
    u = 0
    while True:
        status, u = solve_units(u, st, g, cvec, ct.group_o0, ct.out_to, ct.out_p, active, W, C, loc, fidx)
        if status == 2:
            raise _singular()
        if status == 0:
            val[:] = W[:, :C]
            return
        comp = st.order[st.unit_ptr[u]:st.unit_ptr[u + 1]]
        _sparse_component(comp[active[comp] == 1], g, cvec, ct, active, W, C)
        u += 1


def _sparse_component(comp: np.ndarray, g: np.ndarray, cvec: np.ndarray, ct: CompiledTask, active: np.ndarray,
                      W: np.ndarray, C: int) -> None:
    """The active nodes ``comp`` of one component by a sparse LU (SciPy), into ``W[:, :C]``."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    s = len(comp)
    if not s:
        return
    loc = np.full(ct.n_nodes, -1, np.int64)
    loc[comp] = np.arange(s)
    o0 = ct.group_o0[g[comp]]
    counts = ct.group_o0[g[comp] + 1] - o0
    rows = np.repeat(np.arange(s), counts)
    eidx = _ranges(o0, counts)
    keep = ct.out_p[eidx] > 0.0
    rows, eidx = rows[keep], eidx[keep]
    to = ct.out_to[eidx]
    p = ct.out_p[eidx]
    inside = loc[to] >= 0
    b = cvec[comp].astype(np.float64).copy()
    np.add.at(b, rows[~inside], p[~inside, None] * W[to[~inside], :C])
    M = sp.identity(s, format="csr") - sp.csr_matrix((p[inside], (rows[inside], loc[to[inside]])), shape=(s, s))
    try:
        x = spla.splu(M.tocsc()).solve(b)
    except RuntimeError:  # exactly singular
        raise _singular() from None
    W[comp, :C] = x.reshape(s, -1)


@kernel
def _costs(modes, gsel, mode_cost, group_const, cvec):
    """The one-step cost of every node's group into column 0 of ``cvec`` (0 at goals)."""
    for i in range(modes.shape[0]):
        cvec[i, 0] = 0.0 if modes[i] < 0 else mode_cost[modes[i]] + group_const[gsel[i]]


@kernel
def _improve(modes, gsel, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, inU, allowed, E, tie_rule):
    """One policy-improvement step over the nodes of ``U`` with several groups: switch to the first
    cheapest allowed group when it beats the current one beyond the tie rule (``tie_rule=0``), or
    set every node to the first allowed group tying the minimum (``tie_rule=1``). Returns the number of
    nodes changed."""
    changed = 0
    for i in range(modes.shape[0]):
        m = modes[i]
        if m < 0 or inU[i] == 0 or mode_g0[m + 1] - mode_g0[m] == 1:
            continue
        best = np.inf
        bg = -1
        for g in range(mode_g0[m], mode_g0[m + 1]):
            if allowed[g] == 0:
                continue
            v = group_const[g]
            for o in range(group_o0[g], group_o0[g + 1]):
                if out_p[o] > 0.0:
                    v += out_p[o] * E[out_to[o]]
            if v < best:
                best = v
                bg = g
        if tie_rule == 1:
            for g in range(mode_g0[m], mode_g0[m + 1]):
                if allowed[g] == 0:
                    continue
                v = group_const[g]
                for o in range(group_o0[g], group_o0[g + 1]):
                    if out_p[o] > 0.0:
                        v += out_p[o] * E[out_to[o]]
                if ties(v, best):
                    if g != gsel[i]:
                        gsel[i] = g
                        changed += 1
                    break
            continue
        g = gsel[i]
        cur = group_const[g]
        for o in range(group_o0[g], group_o0[g + 1]):
            if out_p[o] > 0.0:
                cur += out_p[o] * E[out_to[o]]
        if best < cur and not ties(best, cur):
            gsel[i] = bg
            changed += 1
    return changed


@kernel
def _can_reach(modes, gsel, group_o0, out_to, out_p, fail_out, targets, use_abort, mark):
    """Mark the nodes from which the chain of ``gsel`` reaches a ``targets`` node (or, with
    ``use_abort``, an abort) with positive probability."""
    n = modes.shape[0]
    cnt = np.zeros(n + 1, np.int64)
    for i in range(n):
        if modes[i] >= 0:
            g = gsel[i]
            for o in range(group_o0[g], group_o0[g + 1]):
                if out_p[o] > 0.0:
                    cnt[out_to[o] + 1] += 1
    for i in range(n):
        cnt[i + 1] += cnt[i]
    pred = np.empty(cnt[n], np.int64)
    fill = cnt[:n].copy()
    for i in range(n):
        if modes[i] >= 0:
            g = gsel[i]
            for o in range(group_o0[g], group_o0[g + 1]):
                if out_p[o] > 0.0:
                    t = out_to[o]
                    pred[fill[t]] = i
                    fill[t] += 1
    queue = np.empty(n, np.int64)
    tail = 0
    for i in range(n):
        mark[i] = 0
        hit = targets[i] == 1
        if not hit and use_abort and modes[i] >= 0 and _abort_mass(gsel[i], group_o0, out_p, fail_out) > 0.0:
            hit = True
        if hit:
            mark[i] = 1
            queue[tail] = i
            tail += 1
    head = 0
    while head < tail:
        t = queue[head]
        head += 1
        for q in range(cnt[t], cnt[t + 1]):
            u = pred[q]
            if mark[u] == 0:
                mark[u] = 1
                queue[tail] = u
                tail += 1


@kernel
def _allowed_groups(modes, mode_g0, group_o0, out_to, out_p, inU, allowed):
    """``allowed[g] = 1`` for the plan's groups at nodes of ``U`` whose successors all lie in ``U``."""
    for g in range(allowed.shape[0]):
        allowed[g] = 0
    multi = 0
    for i in range(modes.shape[0]):
        m = modes[i]
        if m < 0 or inU[i] == 0:
            continue
        k = 0
        for g in range(mode_g0[m], mode_g0[m + 1]):
            ok = 1
            for o in range(group_o0[g], group_o0[g + 1]):
                if out_p[o] > 0.0 and inU[out_to[o]] == 0:
                    ok = 0
                    break
            allowed[g] = ok
            k += ok
        if k > 1:
            multi += 1
    return multi


def evaluate(ct: CompiledTask, plan: np.ndarray, *, success: bool = True,
             structure: LoopStructure | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """``(E, P)`` at every node (evaluation order) for the 0/1 plan vector ``plan``; ``P`` is None
    without ``success`` (E alone costs about half)."""
    E, P, _ = evaluate_full(ct, plan, success=success, structure=structure)
    return E, P


def _singular() -> PlanError:
    return PlanError("the plan's loops are numerically singular: it finishes with probability 1, but the "
                     "chance to leave a loop per pass is below double precision (E would exceed ~1e16 passes)")


def evaluate_full(ct: CompiledTask, plan: np.ndarray, *, success: bool = True,
                  structure: LoopStructure | None = None) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """``(E, P, gsel)``: also the group each node follows (``-1`` at goals); ``P`` is None without
    ``success``. ``structure`` defaults to ``ct.loops`` (one of a graph with these edges or more)."""
    n = ct.n_nodes
    st = ct.loops if structure is None else structure
    plan = np.ascontiguousarray(plan, np.int8)
    modes = plan_modes(ct.mode_auto, ct.mode_man, ct.switch, plan)
    goal = modes < 0
    gsel = np.where(goal, -1, ct.mode_g0[np.maximum(modes, 0)])
    if ct.single_group and chain_ends(st, modes, gsel, ct.group_o0, ct.out_to, ct.out_p, ct.fail_out,
                                      np.zeros(n, np.int8)):
        # one group per mode and every node can end: the chain ends with probability 1 everywhere
        inU = np.ones(n, np.int8)
        multi = 0
        allowed = np.zeros(0, np.int8)
    else:
        inU = np.zeros(n, np.int8)
        pred_ptr, pred_out, out_group = ct.predecessors
        proper_set(modes, ct.mode_g0, ct.group_o0, ct.out_to, ct.out_p, ct.fail_out, pred_ptr, pred_out, out_group,
                   inU, gsel)
        outside = (inU == 0) & ~goal
        gsel[outside] = ct.mode_g0[modes[outside]]  # no proper choice: the first group (E = inf there)
        allowed = np.zeros(len(ct.group_const), np.int8)
        multi = _allowed_groups(modes, ct.mode_g0, ct.group_o0, ct.out_to, ct.out_p, inU, allowed)
    outside = (inU == 0) & ~goal
    active = ((inU == 1) & ~goal).astype(np.int8)
    cost1 = np.zeros((n, 1))
    E1 = np.zeros((n, 1))

    def solve_e() -> None:
        _costs(modes, gsel, ct.mode_cost, ct.group_const, cost1)
        solve_chain(gsel, cost1, ct, active, E1, structure=st)

    if multi:  # policy iteration on E alone
        solve_e()
        while _improve(modes, gsel, ct.mode_cost, ct.mode_g0, ct.group_const, ct.group_o0, ct.out_to, ct.out_p, inU,
                       allowed, E1.reshape(n), 0):
            solve_e()
        # the tie rule, where it keeps the chain ending with probability 1
        tied = gsel.copy()
        if _improve(modes, tied, ct.mode_cost, ct.mode_g0, ct.group_const, ct.group_o0, ct.out_to, ct.out_p, inU,
                    allowed, E1.reshape(n), 1):
            mark = np.empty(n, np.int8)
            _can_reach(modes, tied, ct.group_o0, ct.out_to, ct.out_p, ct.fail_out, goal.astype(np.int8), True, mark)
            if np.all(mark[active == 1] == 1):
                gsel = tied
                solve_e()
    if success:  # E and P of the final choice in one solve (E's column is the same as alone)
        V = np.zeros((n, 2))
        V[goal, 1] = 1.0
        cvec = np.zeros((n, 2))
        _costs(modes, gsel, ct.mode_cost, ct.group_const, cvec)
        solve_chain(gsel, cvec, ct, active, V, structure=st)
    else:
        if not multi:
            solve_e()
        V = E1
    if not np.isfinite(V).all() or (V[:, 0] < -1e-9 * (1.0 + np.abs(V[:, 0]).max())).any():
        raise _singular()  # costs are >= 0: a negative or non-finite value is a singular solve
    E = np.where(inU == 1, V[:, 0], np.inf)
    P = V[:, 1].copy() if success else None
    if P is not None and outside.any():
        # P where the task may never end: on the nodes that can reach a goal under the choice
        mark = np.empty(n, np.int8)
        _can_reach(modes, gsel, ct.group_o0, ct.out_to, ct.out_p, ct.fail_out, goal.astype(np.int8), False, mark)
        p_active = ((mark == 1) & outside).astype(np.int8)
        if p_active.any():
            W = P.reshape(n, 1).copy()
            solve_chain(gsel, np.zeros((n, 1)), ct, p_active, W, structure=st)
            P = W[:, 0]
    if P is not None:
        np.clip(P, 0.0, 1.0, out=P)  # a probability: rounding in the solve may leave it a few ulp outside
    gsel[goal] = -1
    return E, P, gsel


# -- the per-node relaxation (optimum, branch and bound) ------------------------------------------
def relaxed(ct: CompiledTask, decided: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The independent-per-node relaxation on a graph with loops: decided subtasks (0/1) fixed,
    every switchable node of an undecided one (-1) free to take either mode, each node its cheapest
    group; solved exactly as one stochastic shortest-path problem whose actions are (mode, group)
    pairs. A lower bound over the consistent plans (it optimises over a superset of them).

    Returns ``(E, choice, reach)``: E at every node, the mode taken at each switchable node (1
    autonomous, 0 manual; manual on ties), and the nodes the relaxed policy reaches from the start.
    """
    n = ct.n_nodes
    decided = np.asarray(decided, np.int8)
    free = (ct.switch >= 0) & (decided[np.maximum(ct.switch, 0)] < 0) if len(decided) else np.zeros(n, bool)
    plan = np.where(decided > 0, 1, 0).astype(np.int8)
    modes = plan_modes(ct.mode_auto, ct.mode_man, ct.switch, plan)
    # the groups of each node's action set, manual first (ties go to manual), with the mode cost folded in
    first = np.where(free, ct.mode_man, modes)
    second = np.where(free, ct.mode_auto, -1)
    ga0 = np.where(first >= 0, ct.mode_g0[np.maximum(first, 0)], 0)
    ga1 = np.where(first >= 0, ct.mode_g0[np.maximum(first, 0) + 1], 0)
    gb0 = np.where(second >= 0, ct.mode_g0[np.maximum(second, 0)], 0)
    gb1 = np.where(second >= 0, ct.mode_g0[np.maximum(second, 0) + 1], 0)
    na, nb_ = ga1 - ga0, gb1 - gb0
    per = na + nb_
    gl = np.concatenate([_ranges(ga0, na), _ranges(gb0, nb_)])
    owner = np.concatenate([np.repeat(np.arange(n), na), np.repeat(np.arange(n), nb_)])
    order = np.argsort(owner, kind="stable")
    gl = gl[order]
    mode_of_group = np.repeat(np.concatenate([first, second]), np.concatenate([na, nb_]))[order]
    mcost = np.where(mode_of_group >= 0, ct.mode_cost[np.maximum(mode_of_group, 0)], 0.0)
    new_mode_g0 = np.zeros(n + 1, np.int64)
    np.cumsum(per, out=new_mode_g0[1:])
    o0 = ct.group_o0[gl]
    cnt = ct.group_o0[gl + 1] - o0
    eidx = _ranges(o0, cnt)
    new_group_o0 = np.zeros(len(gl) + 1, np.int64)
    np.cumsum(cnt, out=new_group_o0[1:])
    fo = ct.fail_out[gl]
    new_fail = np.where(fo >= 0, new_group_o0[:-1] + (fo - o0), -1)
    rct = CompiledTask(ids=ct.ids, index=ct.index, start=ct.start, switchable=(),
                       mode_auto=np.where(modes >= 0, np.arange(n), -1), mode_man=np.where(modes >= 0, np.arange(n), -1),
                       switch=np.full(n, -1, np.int64), mode_cost=np.zeros(n), mode_g0=new_mode_g0,
                       group_const=ct.group_const[gl] + mcost, group_o0=new_group_o0, out_to=ct.out_to[eidx],
                       out_p=ct.out_p[eidx], fail_out=new_fail, cyclic=True)
    E, _, gsel = evaluate_full(rct, np.zeros(0, np.int8), success=False, structure=ct.loops)
    choice = np.full(n, -1, np.int8)
    sw = ct.switch >= 0
    live = sw & (gsel >= 0)
    g_orig_auto = np.zeros(n, bool)
    g_orig_auto[live] = _in_mode(gl[gsel[live]], ct.mode_auto[live], ct.mode_g0)
    choice[sw] = np.where(free[sw], g_orig_auto[sw], plan[ct.switch[sw]]).astype(np.int8)
    reach = np.zeros(n, np.int8)
    _forward(gsel, new_group_o0, rct.out_to, rct.out_p, ct.start, reach)
    return E, choice, reach


def _in_mode(groups: np.ndarray, modes: np.ndarray, mode_g0: np.ndarray) -> np.ndarray:
    return (groups >= mode_g0[modes]) & (groups < mode_g0[modes + 1])


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``concat(arange(s, s + c))`` over the pairs."""
    counts = np.asarray(counts, np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    offs = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.repeat(np.asarray(starts, np.int64), counts) + offs


@kernel
def _forward(gsel, group_o0, out_to, out_p, start, reach):
    """Mark the nodes the chain of ``gsel`` reaches from ``start``."""
    n = reach.shape[0]
    stack = np.empty(n, np.int64)
    reach[start] = 1
    stack[0] = start
    top = 1
    while top > 0:
        top -= 1
        v = stack[top]
        g = gsel[v]
        if g < 0:
            continue
        for o in range(group_o0[g], group_o0[g + 1]):
            w = out_to[o]
            if out_p[o] > 0.0 and reach[w] == 0:
                reach[w] = 1
                stack[top] = w
                top += 1
