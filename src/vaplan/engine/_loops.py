"""The loop solver: E and P of a plan on a task graph with loops (compiled).

Under a plan the task is an absorbing Markov chain when every mode has one group (Model III), else a
stochastic shortest-path problem whose actions are the groups (Models I/II). The definitions are those
of :mod:`vaplan.engine.reference`; this module computes them exactly, fast:

1. :func:`proper_set`: the nodes from which some group choice ends (goal or abort) with probability 1
   (the greatest fixpoint of an attractor computation, linear time per round), with an attractor
   strategy, which is proper. Elsewhere E is ``+inf``.
2. The chain of a group choice is solved exactly (:func:`solve_chain`): strongly connected components
   (Tarjan) in topological order, successors first; a single node directly (a self-loop divides by
   ``1 - p_self``), a component of up to ``dense_max`` nodes by a dense solve, a bigger one by the
   affine trick: cut the edges into a few re-entry nodes ``F`` (the most entered ones, e.g. the start
   node of restarts), so that every value is affine in ``x_F``; one sweep over the rest (its own small
   components solved densely) gives the coefficients, an ``|F| x |F|`` solve gives ``x_F``. A
   component that no small ``F`` breaks up is solved by a sparse LU (SciPy).
3. With several groups: policy iteration from the proper strategy, switching a node only when another
   group is cheaper beyond the tie rule (so it stays proper and ends at the optimum over proper
   policies), then the tie rule (the first group tying the minimum) where it keeps the chain proper.
4. P (reach a goal) by the same chain solver, on the nodes that can reach a goal under the choice.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from vaplan.engine._compiled import CompiledTask
from vaplan.engine._kernels import ties

__all__ = ["evaluate", "proper_set", "solve_chain", "DENSE_MAX", "F_MAX"]

_JIT = {"cache": True, "nogil": True, "boundscheck": False}

#: Components up to this many nodes are solved densely.
DENSE_MAX = 192
#: At most this many re-entry nodes are cut in a bigger component before the sparse LU takes over.
F_MAX = 16


@nb.njit(**_JIT)
def plan_modes(mode_auto, mode_man, switch, plan):
    """The mode each node runs under the plan (``-1`` at goals)."""
    n = mode_auto.shape[0]
    out = np.empty(n, np.int64)
    for i in range(n):
        s = switch[i]
        out[i] = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
    return out


@nb.njit(**_JIT)
def _abort_mass(g, group_o0, out_p, fail_out):
    """The probability that group ``g`` ends the task by failing (its failure has no ``failure_to``)."""
    if fail_out[g] >= 0:
        return 0.0
    s = 0.0
    for o in range(group_o0[g], group_o0[g + 1]):
        s += out_p[o]
    return max(0.0, 1.0 - s)


@nb.njit(**_JIT)
def proper_set(modes, mode_g0, group_o0, out_to, out_p, fail_out, inU, strategy):
    """Mark in ``inU`` the nodes from which some group choice ends with probability 1 and put such a
    choice (an attractor strategy) in ``strategy`` (group index per node, ``-1`` at goals and outside).

    Prob1E: repeat ``R = attractor(end)`` using only groups whose successors all lie in ``U``, then
    ``U = R``, until stable."""
    n = modes.shape[0]
    n_groups = group_o0.shape[0] - 1
    # predecessor lists: target node -> groups with an outcome there
    cnt = np.zeros(n + 1, np.int64)
    for g in range(n_groups):
        for o in range(group_o0[g], group_o0[g + 1]):
            if out_p[o] > 0.0:
                cnt[out_to[o] + 1] += 1
    for i in range(n):
        cnt[i + 1] += cnt[i]
    pred = np.empty(cnt[n], np.int64)
    fill = cnt[:n].copy()
    for g in range(n_groups):
        for o in range(group_o0[g], group_o0[g + 1]):
            if out_p[o] > 0.0:
                t = out_to[o]
                pred[fill[t]] = g
                fill[t] += 1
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
            for q in range(cnt[t], cnt[t + 1]):
                g = pred[q]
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


@nb.njit(**_JIT)
def _tarjan(nodes, gsel, group_o0, out_to, out_p, member, cut, comp_nodes, comp_ptr, idx, low, onst, stk,
            cs_node, cs_ptr):
    """Strongly connected components of the chain restricted to ``member`` nodes, edges into ``cut``
    nodes removed, from the roots ``nodes``; emitted successors first into ``comp_nodes`` (CSR
    ``comp_ptr``). Returns the number of components. ``idx`` must be ``-1`` on ``nodes``; it is left
    set (the caller resets it)."""
    counter = 0
    sp = 0
    nc = 0
    w_out = 0
    comp_ptr[0] = 0
    for r in range(nodes.shape[0]):
        root = nodes[r]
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
        cs_ptr[0] = group_o0[gsel[root]]
        while top >= 0:
            v = cs_node[top]
            e = cs_ptr[top]
            if e < group_o0[gsel[v] + 1]:
                cs_ptr[top] = e + 1
                w = out_to[e]
                if out_p[e] <= 0.0 or member[w] == 0 or cut[w] == 1:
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
                    cs_ptr[top] = group_o0[gsel[w]]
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


@nb.njit(**_JIT)
def _row(v, gsel, cvec, group_o0, out_to, out_p, active, val, loc, cut, fpos, done, A, R, rhs):
    """The right-hand side of node ``v``'s equation over known values: ``rhs[0]`` the constant,
    ``rhs[1 + j]`` the coefficient of ``x_{F_j}``. Edges to nodes of the current block (``loc >= 0``,
    not ``done``) are left out (the caller puts them in the matrix)."""
    for r in range(R):
        rhs[r] = 0.0
    rhs[0] = cvec[v]
    g = gsel[v]
    for e in range(group_o0[g], group_o0[g + 1]):
        p = out_p[e]
        if p <= 0.0:
            continue
        w = out_to[e]
        if active[w] == 0:
            rhs[0] += p * val[w]
        elif loc[w] < 0:  # active, outside this block: already solved
            rhs[0] += p * val[w]
        elif cut[w] == 1:
            rhs[1 + fpos[loc[w]]] += p
        elif done[loc[w]] == 1:
            lw = loc[w]
            for r in range(R):
                rhs[r] += p * A[lw, r]


@nb.njit(**_JIT)
def _solve_block(comp, gsel, cvec, group_o0, out_to, out_p, active, val, loc, cut, fpos, done, A, R, sub):
    """Rows of ``A`` (local positions) for the nodes of one component ``comp`` of the cut graph."""
    s = comp.shape[0]
    rhs = np.empty(R)
    if s == 1:
        v = comp[0]
        _row(v, gsel, cvec, group_o0, out_to, out_p, active, val, loc, cut, fpos, done, A, R, rhs)
        self_p = 0.0
        g = gsel[v]
        for e in range(group_o0[g], group_o0[g + 1]):
            if out_to[e] == v and cut[v] == 0:
                self_p += out_p[e]
        lv = loc[v]
        d = 1.0 - self_p
        for r in range(R):
            A[lv, r] = rhs[r] / d
        done[lv] = 1
        return
    for j in range(s):
        sub[comp[j]] = j
    M = np.zeros((s, s))
    B = np.empty((s, R))
    for j in range(s):
        v = comp[j]
        M[j, j] = 1.0
        _row(v, gsel, cvec, group_o0, out_to, out_p, active, val, loc, cut, fpos, done, A, R, rhs)
        for r in range(R):
            B[j, r] = rhs[r]
        g = gsel[v]
        for e in range(group_o0[g], group_o0[g + 1]):
            w = out_to[e]
            if out_p[e] > 0.0 and active[w] == 1 and loc[w] >= 0 and cut[w] == 0 and done[loc[w]] == 0:
                M[j, sub[w]] -= out_p[e]
    X = np.linalg.solve(M, B)
    for j in range(s):
        lv = loc[comp[j]]
        for r in range(R):
            A[lv, r] = X[j, r]
        done[lv] = 1


@nb.njit(**_JIT)
def solve_components(k0, comp_nodes, comp_ptr, nc, gsel, cvec, group_o0, out_to, out_p, active, val,
                     dense_max, f_max):
    """Solve the chain's components ``k0..nc-1`` in order into ``val``; return ``-1`` when done, or
    the index of a component left to the sparse solver (resume at the next one)."""
    n = val.shape[0]
    loc = np.full(n, -1, np.int64)
    sub = np.empty(n, np.int64)
    cut0 = np.zeros(n, np.int8)
    fpos0 = np.zeros(1, np.int64)
    for k in range(k0, nc):
        comp = comp_nodes[comp_ptr[k]:comp_ptr[k + 1]]
        s = comp.shape[0]
        if s <= dense_max:
            A = np.empty((s, 1))
            done = np.zeros(s, np.int8)
            for j in range(s):
                loc[comp[j]] = j
            _solve_block(comp, gsel, cvec, group_o0, out_to, out_p, active, val, loc, cut0, fpos0, done, A, 1,
                         sub)
            for j in range(s):
                val[comp[j]] = A[j, 0]
                loc[comp[j]] = -1
            continue
        if not _affine(comp, gsel, cvec, group_o0, out_to, out_p, active, val, loc, sub, dense_max, f_max):
            return k
    return -1


@nb.njit(**_JIT)
def _affine(S, gsel, cvec, group_o0, out_to, out_p, active, val, loc, sub, dense_max, f_max):
    """Solve one big component ``S`` by cutting re-entry nodes (see the module docstring); ``False``
    when ``f_max`` cuts do not break it into components of at most ``dense_max`` nodes."""
    s = S.shape[0]
    n = val.shape[0]
    inS = np.zeros(n, np.int8)
    for j in range(s):
        loc[S[j]] = j
        inS[S[j]] = 1
    indeg = np.zeros(s, np.int64)
    for j in range(s):
        v = S[j]
        g = gsel[v]
        for e in range(group_o0[g], group_o0[g + 1]):
            w = out_to[e]
            if out_p[e] > 0.0 and w != v and loc[w] >= 0:
                indeg[loc[w]] += 1
    cut = np.zeros(n, np.int8)
    fpos = np.full(s, -1, np.int64)
    F = np.empty(f_max, np.int64)
    nf = 0
    comp_nodes = np.empty(s, np.int64)
    comp_ptr = np.empty(s + 1, np.int64)
    idx = np.full(n, -1, np.int64)
    low = np.empty(n, np.int64)
    onst = np.zeros(n, np.int8)
    stk = np.empty(s, np.int64)
    cs_node = np.empty(s, np.int64)
    cs_ptr = np.empty(s, np.int64)
    big = S
    nc = 0
    while True:
        # cut the most entered node of the biggest remaining component
        best = -1
        for j in range(big.shape[0]):
            lj = loc[big[j]]
            if cut[big[j]] == 0 and (best < 0 or indeg[lj] > indeg[loc[big[best]]]):
                best = j
        if best < 0 or nf == f_max:
            for j in range(s):
                loc[S[j]] = -1
            return False
        v = big[best]
        cut[v] = 1
        fpos[loc[v]] = nf
        F[nf] = v
        nf += 1
        for j in range(s):
            idx[S[j]] = -1
        nc = _tarjan(S, gsel, group_o0, out_to, out_p, inS, cut, comp_nodes, comp_ptr, idx, low, onst, stk,
                     cs_node, cs_ptr)
        largest = 0
        for k in range(nc):
            if comp_ptr[k + 1] - comp_ptr[k] > comp_ptr[largest + 1] - comp_ptr[largest]:
                largest = k
        if comp_ptr[largest + 1] - comp_ptr[largest] <= dense_max:
            break
        big = comp_nodes[comp_ptr[largest]:comp_ptr[largest + 1]].copy()
    R = nf + 1
    A = np.empty((s, R))
    done = np.zeros(s, np.int8)
    for k in range(nc):
        _solve_block(comp_nodes[comp_ptr[k]:comp_ptr[k + 1]], gsel, cvec, group_o0, out_to, out_p, active, val,
                     loc, cut, fpos, done, A, R, sub)
    M = np.eye(nf)
    b = np.empty(nf)
    for j in range(nf):
        lf = loc[F[j]]
        b[j] = A[lf, 0]
        for q in range(nf):
            M[j, q] -= A[lf, 1 + q]
    x = np.linalg.solve(M, b)
    for j in range(s):
        v = S[j]
        acc = A[j, 0]
        for q in range(nf):
            acc += A[j, 1 + q] * x[q]
        val[v] = acc
        loc[v] = -1
    return True


def solve_chain(gsel: np.ndarray, cvec: np.ndarray, ct: CompiledTask, active: np.ndarray, val: np.ndarray, *,
                dense_max: int = DENSE_MAX, f_max: int = F_MAX) -> None:
    """Solve ``v_i = c_i + sum_o p_o v_{o.to}`` for the ``active`` nodes (each following group
    ``gsel[i]``; the chain must leave the active set with probability 1), in place in ``val``, whose
    other entries are the given values of the inactive nodes."""
    n = ct.n_nodes
    nodes = np.flatnonzero(active).astype(np.int64)
    comp_nodes = np.empty(len(nodes), np.int64)
    comp_ptr = np.empty(len(nodes) + 1, np.int64)
    idx = np.full(n, -1, np.int64)
    work = [np.empty(n, np.int64), np.zeros(n, np.int8), np.empty(n, np.int64), np.empty(n, np.int64),
            np.empty(n, np.int64)]
    g = np.where(gsel >= 0, gsel, 0).astype(np.int64)
    nc = _tarjan(nodes, g, ct.group_o0, ct.out_to, ct.out_p, active, np.zeros(n, np.int8), comp_nodes, comp_ptr,
                 idx, *work)
    k = 0
    while True:
        k = solve_components(k, comp_nodes, comp_ptr, nc, g, cvec, ct.group_o0, ct.out_to, ct.out_p, active, val,
                             dense_max, f_max)
        if k < 0:
            return
        _sparse_component(comp_nodes[comp_ptr[k]:comp_ptr[k + 1]], g, cvec, ct, active, val)
        k += 1


def _sparse_component(comp: np.ndarray, g: np.ndarray, cvec: np.ndarray, ct: CompiledTask, active: np.ndarray,
                      val: np.ndarray) -> None:
    """One component by a sparse LU (SciPy), the fallback of :func:`solve_components`."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    s = len(comp)
    loc = np.full(ct.n_nodes, -1, np.int64)
    loc[comp] = np.arange(s)
    o0 = ct.group_o0[g[comp]]
    o1 = ct.group_o0[g[comp] + 1]
    counts = o1 - o0
    rows = np.repeat(np.arange(s), counts)
    eidx = np.repeat(o0, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    keep = ct.out_p[eidx] > 0.0
    rows, eidx = rows[keep], eidx[keep]
    to = ct.out_to[eidx]
    p = ct.out_p[eidx]
    inside = loc[to] >= 0
    b = cvec[comp].astype(np.float64).copy()
    np.add.at(b, rows[~inside], p[~inside] * val[to[~inside]])
    M = sp.identity(s, format="csr") - sp.csr_matrix((p[inside], (rows[inside], loc[to[inside]])), shape=(s, s))
    val[comp] = spla.spsolve(M.tocsc(), b)


@nb.njit(**_JIT)
def _costs(modes, gsel, mode_cost, group_const, cvec):
    for i in range(modes.shape[0]):
        cvec[i] = 0.0 if modes[i] < 0 else mode_cost[modes[i]] + group_const[gsel[i]]


@nb.njit(**_JIT)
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


@nb.njit(**_JIT)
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


@nb.njit(**_JIT)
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


def evaluate(ct: CompiledTask, plan: np.ndarray, *, dense_max: int = DENSE_MAX,
             f_max: int = F_MAX) -> tuple[np.ndarray, np.ndarray]:
    """``(E, P)`` at every node (evaluation order) for the 0/1 plan vector ``plan``."""
    E, P, _ = evaluate_full(ct, plan, dense_max=dense_max, f_max=f_max)
    return E, P


def evaluate_full(ct: CompiledTask, plan: np.ndarray, *, dense_max: int = DENSE_MAX,
                  f_max: int = F_MAX) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(E, P, gsel)``: also the group each node follows (``-1`` at goals)."""
    n = ct.n_nodes
    plan = np.ascontiguousarray(plan, np.int8)
    modes = plan_modes(ct.mode_auto, ct.mode_man, ct.switch, plan)
    inU = np.zeros(n, np.int8)
    gsel = np.empty(n, np.int64)
    proper_set(modes, ct.mode_g0, ct.group_o0, ct.out_to, ct.out_p, ct.fail_out, inU, gsel)
    outside = (inU == 0) & (modes >= 0)
    gsel[outside] = ct.mode_g0[modes[outside]]  # no proper choice: the first group (E = inf there)
    goal = modes < 0
    active = ((inU == 1) & ~goal).astype(np.int8)
    allowed = np.zeros(len(ct.group_const), np.int8)
    multi = _allowed_groups(modes, ct.mode_g0, ct.group_o0, ct.out_to, ct.out_p, inU, allowed)
    cvec = np.empty(n)
    E = np.where(inU == 1, 0.0, np.inf)

    def solve():
        _costs(modes, gsel, ct.mode_cost, ct.group_const, cvec)
        E[active == 1] = 0.0
        solve_chain(gsel, cvec, ct, active, E, dense_max=dense_max, f_max=f_max)

    solve()
    if multi:
        while _improve(modes, gsel, ct.mode_cost, ct.mode_g0, ct.group_const, ct.group_o0, ct.out_to, ct.out_p, inU,
                       allowed, E, 0):
            solve()
        # the tie rule, where it keeps the chain ending with probability 1
        tied = gsel.copy()
        if _improve(modes, tied, ct.mode_cost, ct.mode_g0, ct.group_const, ct.group_o0, ct.out_to, ct.out_p, inU,
                    allowed, E, 1):
            mark = np.empty(n, np.int8)
            _can_reach(modes, tied, ct.group_o0, ct.out_to, ct.out_p, ct.fail_out, goal.astype(np.int8), True, mark)
            if np.all(mark[active == 1] == 1):
                gsel = tied
    # P: reach a goal, on the nodes that can reach one under the choice
    mark = np.empty(n, np.int8)
    _can_reach(modes, gsel, ct.group_o0, ct.out_to, ct.out_p, ct.fail_out, goal.astype(np.int8), False, mark)
    P = np.where(goal, 1.0, 0.0)
    p_active = ((mark == 1) & ~goal).astype(np.int8)
    zero = np.zeros(n)
    solve_chain(gsel, zero, ct, p_active, P, dense_max=dense_max, f_max=f_max)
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
    E, _, gsel = evaluate_full(rct, np.zeros(0, np.int8))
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


@nb.njit(**_JIT)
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
