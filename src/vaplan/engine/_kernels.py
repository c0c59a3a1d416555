"""Compiled (Numba) kernels over :class:`~vaplan.engine._compiled.CompiledTask` arrays.

Each is a plain loop over nodes in evaluation order (successors first), so each node is visited once:
``E_g(n) = mu + const_g + sum_o p_o E(o.to)``, ``E(n) = min_g E_g(n)`` (Eq. 3.13-3.15).

The sweeps take the task's arrays as one :class:`~vaplan.engine._compiled.KernelArrays` ``t`` and
unpack it first; the small helpers take only the arrays they read.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_JIT = {"cache": True, "nogil": True, "boundscheck": False}


@nb.njit(**_JIT)
def _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E):
    best = np.inf
    for g in range(mode_g0[m], mode_g0[m + 1]):
        v = group_const[g]
        for o in range(group_o0[g], group_o0[g + 1]):
            v += out_p[o] * E[out_to[o]]
        if v < best:
            best = v
    return mode_cost[m] + best


@nb.njit(**_JIT)
def evaluate(t, plan, E):
    """Fill ``E`` (length N) for the plan vector ``plan`` (1 = autonomous per switchable subtask)."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for i in range(E.shape[0]):
        s = switch[i]
        m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
        if m < 0:
            E[i] = 0.0
        else:
            E[i] = _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)


@nb.njit(**_JIT)
def evaluate_subset(t, plan, nodes, E):
    """Recompute ``E`` only at ``nodes`` (ascending indices); the other entries are taken as given."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for k in range(nodes.shape[0]):
        i = nodes[k]
        s = switch[i]
        m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
        if m < 0:
            E[i] = 0.0
        else:
            E[i] = _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)


@nb.njit(**_JIT)
def _rescore_subset(t, plan, s, aff_ptr, aff_nodes, start, E, scratch):
    """E(start) with subtask ``s`` switched to autonomous, recomputing only its affected nodes
    ``aff_nodes[aff_ptr[s]:aff_ptr[s+1]]`` (its nodes and their ancestors reachable from start,
    ascending) in ``scratch`` (a copy of ``E``), which is restored afterwards."""
    a0, a1 = aff_ptr[s], aff_ptr[s + 1]
    if a1 == a0:
        return E[start]
    plan[s] = 1
    evaluate_subset(t, plan, aff_nodes[a0:a1], scratch)
    value = scratch[start]
    plan[s] = 0
    for k in range(a0, a1):
        scratch[aff_nodes[k]] = E[aff_nodes[k]]
    return value


@nb.njit(**_JIT)
def relaxed(t, decided, E, choice):
    """Lower bound: decided switches (0/1) fixed, undecided (-1) chosen per node (min over modes).

    ``choice[i]`` gets the mode used at switchable node ``i`` (1 autonomous, 0 manual; manual on ties).
    """
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for i in range(E.shape[0]):
        s = switch[i]
        if s < 0:
            m = mode_man[i]
            E[i] = 0.0 if m < 0 else _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)
            choice[i] = -1
        elif decided[s] >= 0:
            m = mode_auto[i] if decided[s] == 1 else mode_man[i]
            E[i] = _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)
            choice[i] = decided[s]
        else:
            va = _mode_value(mode_auto[i], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)
            vm = _mode_value(mode_man[i], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)
            if va < vm:
                E[i] = va
                choice[i] = 1
            else:
                E[i] = vm
                choice[i] = 0


@nb.njit(**_JIT)
def reachable(mode_auto, mode_man, switch, mode_g0, group_o0, out_to, choice, start, reach):
    """Mark nodes reachable from ``start`` through the modes ``choice`` picks (all their groups)."""
    reach[:] = 0
    reach[start] = 1
    for i in range(start, -1, -1):
        if reach[i] == 0:
            continue
        m = mode_auto[i] if (switch[i] >= 0 and choice[i] == 1) else mode_man[i]
        if m < 0:
            continue
        for g in range(mode_g0[m], mode_g0[m + 1]):
            for o in range(group_o0[g], group_o0[g + 1]):
                reach[out_to[o]] = 1


@nb.njit(**_JIT)
def exhaustive(t, K, start, E):
    """Evaluate all 2^K plans; return (best cost, best mask, first in mask order among ties)."""
    plan = np.zeros(K, np.int8)
    best = np.inf
    best_mask = 0
    for mask in range(1 << K):
        for k in range(K):
            plan[k] = (mask >> k) & 1
        evaluate(t, plan, E)
        v = E[start]
        if mask == 0 or v < best - 1e-9 * max(abs(v), abs(best)):
            best = v
            best_mask = mask
    return best, best_mask


@nb.njit(**_JIT)
def reachable_any(mode_auto, mode_man, mode_g0, group_o0, out_to, start, reach):
    """Mark nodes reachable from ``start`` through any mode and any group."""
    reach[:] = 0
    reach[start] = 1
    for i in range(start, -1, -1):
        if reach[i] == 0:
            continue
        for m in (mode_auto[i], mode_man[i]):
            if m < 0:
                continue
            for g in range(mode_g0[m], mode_g0[m + 1]):
                for o in range(group_o0[g], group_o0[g + 1]):
                    reach[out_to[o]] = 1


@nb.njit(**_JIT)
def affected_csr(mode_auto, mode_man, switch, mode_g0, group_o0, out_to, reach, k):
    """Per switchable subtask ``s``: its switchable nodes and their ancestors among ``reach``ed nodes,
    ascending (CSR: ``ptr[s]:ptr[s+1]`` into ``nodes``)."""
    n = switch.shape[0]
    aff = np.zeros(n, np.int8)
    counts = np.zeros(k + 1, np.int64)
    chunks = []
    for s in range(k):
        total = 0
        for i in range(n):
            hit = 0
            if reach[i] == 1:
                if switch[i] == s:
                    hit = 1
                else:
                    for m in (mode_auto[i], mode_man[i]):
                        if m < 0 or hit:
                            continue
                        for g in range(mode_g0[m], mode_g0[m + 1]):
                            for o in range(group_o0[g], group_o0[g + 1]):
                                if aff[out_to[o]] == 1:
                                    hit = 1
                                    break
                            if hit:
                                break
            aff[i] = hit
            total += hit
        idx = np.empty(total, np.int64)
        j = 0
        for i in range(n):
            if aff[i] == 1:
                idx[j] = i
                j += 1
        chunks.append(idx)
        counts[s + 1] = counts[s] + total
    nodes = np.empty(counts[k], np.int64)
    for s in range(k):
        nodes[counts[s]:counts[s + 1]] = chunks[s]
    return counts, nodes


@nb.njit(**_JIT)
def visit_probabilities(mode_auto, mode_man, switch, mode_g0, group_o0, out_to, out_p, plan, start, d):
    """Probability of reaching each node from ``start`` under the plan (first group of each mode;
    only used where every ancestor has single-group modes, so the choice is the only one)."""
    d[:] = 0.0
    d[start] = 1.0
    for i in range(start, -1, -1):
        di = d[i]
        if di == 0.0:
            continue
        s = switch[i]
        m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
        if m < 0:
            continue
        g = mode_g0[m]
        for o in range(group_o0[g], group_o0[g + 1]):
            d[out_to[o]] += di * out_p[o]


@nb.njit(**_JIT)
def between_csr(mode_auto, mode_man, switch, mode_g0, group_o0, out_to, aff_ptr, aff_nodes, k):
    """Per subtask ``s``: the nodes both reachable from and leading to its switchable nodes
    (descendants-or-self of them within their ancestors-or-self set), in start-to-goal order, and
    whether every node of that ancestor set has single-group modes (the fast path's condition)."""
    n = switch.shape[0]
    inaff = np.zeros(n, np.int8)
    desc = np.zeros(n, np.int8)
    counts = np.zeros(k + 1, np.int64)
    eligible = np.ones(k, np.int8)
    chunks = []
    for s in range(k):
        a0, a1 = aff_ptr[s], aff_ptr[s + 1]
        for j in range(a0, a1):
            i = aff_nodes[j]
            inaff[i] = 1
            for m in (mode_auto[i], mode_man[i]):
                if m >= 0 and mode_g0[m + 1] - mode_g0[m] > 1:
                    eligible[s] = 0
        total = 0
        # forward over the ancestor set in start-to-goal order (descending index)
        for j in range(a1 - 1, a0 - 1, -1):
            i = aff_nodes[j]
            if switch[i] == s:
                desc[i] = 1
            if desc[i] == 1:
                total += 1
                for m in (mode_auto[i], mode_man[i]):
                    if m < 0:
                        continue
                    for g in range(mode_g0[m], mode_g0[m + 1]):
                        for o in range(group_o0[g], group_o0[g + 1]):
                            t = out_to[o]
                            if inaff[t] == 1:
                                desc[t] = 1
        idx = np.empty(total, np.int64)
        q = 0
        for j in range(a1 - 1, a0 - 1, -1):
            i = aff_nodes[j]
            if desc[i] == 1:
                idx[q] = i
                q += 1
            desc[i] = 0
            inaff[i] = 0
        chunks.append(idx)
        counts[s + 1] = counts[s] + total
    nodes = np.empty(counts[k], np.int64)
    for s in range(k):
        nodes[counts[s]:counts[s + 1]] = chunks[s]
    return counts, nodes, eligible


@nb.njit(**_JIT)
def ladder_step_fast(t, plan, cand, aff_ptr, aff_nodes, b_ptr, b_nodes, eligible, start, E, scratch, d, dd, inb, out):
    """E(start) for each candidate switch, by the performance-difference identity where it is exact.

    For a candidate ``s`` whose ancestor set has single-group modes only,
    ``E'(start) - E(start) = sum_{n in N_s} d'(n) A(n)`` with ``A(n)`` the advantage of the
    autonomous mode at ``n`` under the current values and ``d'`` the reach probability under the new
    plan, obtained by propagating the change in reach over the nodes between ``N_s``'s nodes only.
    Other candidates are re-evaluated on their ancestor sets (:func:`_rescore_subset`).
    """
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for c in range(cand.shape[0]):
        s = cand[c]
        if eligible[s] == 0:
            out[c] = _rescore_subset(t, plan, s, aff_ptr, aff_nodes, start, E, scratch)
            continue
        b0, b1 = b_ptr[s], b_ptr[s + 1]
        for j in range(b0, b1):
            inb[b_nodes[j]] = 1
        total = 0.0
        for j in range(b0, b1):  # start-to-goal order
            i = b_nodes[j]
            di = d[i]
            ddi = dd[i]
            if switch[i] == s:
                m_new = mode_auto[i]
                m_old = mode_man[i]
                g = mode_g0[m_new]
                for o in range(group_o0[g], group_o0[g + 1]):
                    to = out_to[o]
                    if inb[to] == 1:
                        dd[to] += (di + ddi) * out_p[o]
                g = mode_g0[m_old]
                for o in range(group_o0[g], group_o0[g + 1]):
                    to = out_to[o]
                    if inb[to] == 1:
                        dd[to] -= di * out_p[o]
                adv = _mode_value(m_new, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E) - E[i]
                total += (di + ddi) * adv
            elif ddi != 0.0:
                sw = switch[i]
                m = mode_auto[i] if (sw >= 0 and plan[sw] == 1) else mode_man[i]
                if m >= 0:
                    g = mode_g0[m]
                    for o in range(group_o0[g], group_o0[g + 1]):
                        to = out_to[o]
                        if inb[to] == 1:
                            dd[to] += ddi * out_p[o]
        for j in range(b0, b1):
            inb[b_nodes[j]] = 0
            dd[b_nodes[j]] = 0.0
        out[c] = E[start] + total


@nb.njit(**_JIT)
def score_candidates_full(t, plan, cand, start, E, out):
    """E(start) for each candidate switch by a full evaluation into ``E`` (``plan`` left unchanged).
    Releases the GIL, so callers spread candidates over threads (no OpenMP: fork stays safe)."""
    p = plan.copy()
    for c in range(cand.shape[0]):
        p[cand[c]] = 1
        evaluate(t, p, E)
        out[c] = E[start]
        p[cand[c]] = 0


REL_TIE = 1e-9


@nb.njit(**_JIT)
def ties(a, b):
    """The tie rule: ``|a - b| <= 1e-9 * max(|a|, |b|)``; an infinite value ties only itself."""
    if a == b:
        return True
    d = abs(a - b)
    return d != np.inf and d <= REL_TIE * max(abs(a), abs(b))


@nb.njit(**_JIT)
def group_value(g, group_const, group_o0, out_to, out_p, E):
    """The value of group ``g`` without the mode cost: ``const_g + sum_o p_o E(o.to)``."""
    v = group_const[g]
    for o in range(group_o0[g], group_o0[g + 1]):
        p = out_p[o]
        if p != 0.0:
            v += p * E[out_to[o]]
    return v


@nb.njit(**_JIT)
def chosen_group(m, mode_g0, group_const, group_o0, out_to, out_p, E):
    """The group mode ``m`` follows: the first whose value ties the minimum (relative ``1e-9``)."""
    g0, g1 = mode_g0[m], mode_g0[m + 1]
    if g1 - g0 == 1:
        return g0
    best = np.inf
    for g in range(g0, g1):
        v = group_value(g, group_const, group_o0, out_to, out_p, E)
        if v < best:
            best = v
    for g in range(g0, g1):
        v = group_value(g, group_const, group_o0, out_to, out_p, E)
        if ties(v, best):
            return g
    return g0


@nb.njit(**_JIT)
def success(mode_auto, mode_man, switch, mode_g0, group_const, group_o0, out_to, out_p, plan, E, P):
    """Fill ``P`` (length N), the probability of reaching a goal, for the plan vector ``plan``, each
    node following its :func:`chosen_group` under the values ``E`` (acyclic graphs)."""
    for i in range(P.shape[0]):
        s = switch[i]
        m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
        if m < 0:
            P[i] = 1.0
            continue
        g = chosen_group(m, mode_g0, group_const, group_o0, out_to, out_p, E)
        v = 0.0
        for o in range(group_o0[g], group_o0[g + 1]):
            v += out_p[o] * P[out_to[o]]
        P[i] = v


@nb.njit(**_JIT)
def evaluate_success(t, plan, E, P):
    """:func:`evaluate` then :func:`success`: ``E`` and ``P`` for ``plan`` in one call (Eq. 3.8)."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    evaluate(t, plan, E)
    success(mode_auto, mode_man, switch, mode_g0, group_const, group_o0, out_to, out_p, plan, E, P)


# -- the fast JSON reader's raw arrays, laid out in evaluation order --------------------------------
@nb.njit(**_JIT)
def compile_arrays(order, node_m0, node_auto, node_man, node_sub, sw_pos, mode_cost, mode_g0, group_fc,
                   group_o0, out_to, out_p, out_cost, c_mode_auto, c_mode_man, c_switch, c_mode_cost,
                   c_mode_g0, c_group_const, c_group_o0, c_out_to, c_out_p):
    """Lay the declaration-order arrays out in evaluation order (``order``), as compile_task does.

    ``node_m0[d]:node_m0[d+1]`` are node ``d``'s modes; ``node_auto`` / ``node_man`` its autonomous
    and manual mode (``-1`` when absent; for a fixed step both are -1 and its one mode is
    ``node_m0[d]``). Output arrays are preallocated to the declared totals.
    """
    n = order.shape[0]
    pos = np.empty(n, np.int64)
    for i in range(n):
        pos[order[i]] = i
    nm = 0
    ng = 0
    no = 0
    c_mode_g0[0] = 0
    c_group_o0[0] = 0
    for i in range(n):
        d = order[i]
        m0 = node_m0[d]
        m1 = node_m0[d + 1]
        if m1 == m0:  # goal
            c_mode_auto[i] = -1
            c_mode_man[i] = -1
            c_switch[i] = -1
            continue
        both = node_auto[d] >= 0 and node_man[d] >= 0
        for which in range(2 if both else 1):
            if both:
                m = node_auto[d] if which == 0 else node_man[d]
            else:
                m = m0
            for g in range(mode_g0[m], mode_g0[m + 1]):
                psum = 0.0
                const = 0.0
                for o in range(group_o0[g], group_o0[g + 1]):
                    p = out_p[o]
                    c_out_to[no] = pos[out_to[o]]
                    c_out_p[no] = p
                    no += 1
                    psum += p
                    const += p * out_cost[o]
                miss = 1.0 - psum
                if miss < 0.0:
                    miss = 0.0
                const += miss * group_fc[g]
                c_group_const[ng] = const
                ng += 1
                c_group_o0[ng] = no
            c_mode_cost[nm] = mode_cost[m]
            nm += 1
            c_mode_g0[nm] = ng
            if which == 0:
                c_mode_auto[i] = nm - 1
            if which == 1 or not both:
                c_mode_man[i] = nm - 1
        c_switch[i] = sw_pos[node_sub[d]] if both else -1


@nb.njit(**_JIT)
def score_candidates_pair(t, plan, cand, start, X, E0, E1, out0, out1):
    """:func:`score_candidates_full` on a graph cut at the start (node 0 stands for ``x = E(start)``,
    single-group modes only): each candidate's E(start) for ``x = 0`` and ``x = X`` in one sweep
    (``plan`` left unchanged)."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    p = plan.copy()
    n = E0.shape[0]
    for c in range(cand.shape[0]):
        p[cand[c]] = 1
        E0[0] = 0.0
        E1[0] = X
        for i in range(1, n):
            s = switch[i]
            m = mode_auto[i] if (s >= 0 and p[s] == 1) else mode_man[i]
            if m < 0:
                E0[i] = 0.0
                E1[i] = 0.0
                continue
            g = mode_g0[m]
            v0 = group_const[g]
            v1 = v0
            for o in range(group_o0[g], group_o0[g + 1]):
                q = out_p[o]
                to = out_to[o]
                v0 += q * E0[to]
                v1 += q * E1[to]
            E0[i] = mode_cost[m] + v0
            E1[i] = mode_cost[m] + v1
        out0[c] = E0[start]
        out1[c] = E1[start]
        p[cand[c]] = 0
