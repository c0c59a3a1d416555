"""The acyclic sweeps, the group and tie rules and the ladder's scorers, over the flat arrays of a
:class:`~vaplan.engine._compiled.CompiledTask` (kernels: compiled by Numba for big tasks, plain Python
for small ones, :mod:`vaplan.engine._jit`).

Each is a plain loop over nodes in evaluation order (successors first), so each node is visited once:
``E_g(n) = mu + const_g + sum_o p_o E(o.to)``, ``E(n) = min_g E_g(n)`` (Eq. 3.13-3.15).

The sweeps take the task's arrays as one :class:`~vaplan.engine._compiled.KernelArrays` ``t`` and
unpack it first; the small helpers take only the arrays they read.
"""

from __future__ import annotations

import numpy as np

from vaplan.engine._jit import array_work, kernel
from vaplan.model._task import PROB_TOL

#: The relative tolerance within which two costs tie (:func:`ties`).
REL_TIE = 1e-9


@kernel(inline="always")
def ties(a, b):
    """Whether two costs tie: ``|a - b| <= 1e-9 * max(|a|, |b|)``; ``inf`` ties only itself.

    The one tie rule of vaplan (the greedy choice, the group a mode follows, policy iteration).

    Parameters
    ----------
    a, b : float
        The costs to compare.

    Returns
    -------
    bool
        True when the costs are equal up to the relative tolerance :data:`REL_TIE`.

    Examples
    --------
    >>> from vaplan.engine import ties
    >>> ties(1.0, 1.0 + 1e-12), ties(1.0, 1.001), ties(float("inf"), 1e300), ties(float("inf"), float("inf"))
    (True, False, False, True)
    """
    if a == b:
        return True
    d = abs(a - b)
    return d != np.inf and d <= REL_TIE * max(abs(a), abs(b))


def _per_candidate_work(args: tuple) -> float:
    """A candidate scorer's work: the task's arrays once per candidate (``args[2]`` the candidates)."""
    return array_work(args[:1]) * max(1, args[2].shape[0])


@kernel
def _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E):
    best = np.inf
    for g in range(mode_g0[m], mode_g0[m + 1]):
        v = group_const[g]
        for o in range(group_o0[g], group_o0[g + 1]):
            v += out_p[o] * E[out_to[o]]
        if v < best:
            best = v
    return mode_cost[m] + best


@kernel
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


@kernel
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


@kernel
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


@kernel
def relaxed_nodes(t, decided, nodes, E, choice):
    """The per-node relaxation recomputed at ``nodes`` (ascending; the other entries of ``E`` are taken
    as given): decided switches (0/1) fixed, each node of an undecided one (-1) taking its cheaper mode
    (manual on ties). ``choice[i]`` gets the mode used at switchable node ``i`` (1 autonomous, 0
    manual), -1 at nodes without a switch."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for k in range(nodes.shape[0]):
        i = nodes[k]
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


@kernel
def relaxed(t, decided, E, choice):
    """Lower bound (:func:`relaxed_nodes` over every node): decided switches (0/1) fixed, undecided
    (-1) chosen per node (min over modes). ``choice[i]`` gets the mode used at switchable node ``i``
    (1 autonomous, 0 manual; manual on ties)."""
    relaxed_nodes(t, decided, np.arange(E.shape[0]), E, choice)


@kernel
def relaxed_subset(t, nodes, E, choice):
    """:func:`relaxed_nodes` with every switch free."""
    relaxed_nodes(t, np.full(max(1, t.switch.shape[0]), -1, np.int8), nodes, E, choice)


@kernel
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


@kernel(work=lambda args: array_work(args[:1]) * 2.0 ** args[1])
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


@kernel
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


@kernel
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


@kernel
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


@kernel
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


@kernel(work=_per_candidate_work)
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


@kernel
def _mode_vec(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, r0, r1, out, gt):
    """``_mode_value`` for the rows ``r0:r1`` of the transposed value matrix ``ST`` (N x R) at once,
    with the same operations in the same order per row (so the same bits)."""
    g0, g1 = mode_g0[m], mode_g0[m + 1]
    mc = mode_cost[m]
    if g1 - g0 == 1:  # one group: best = v, no minimum to take
        c = group_const[g0]
        for r in range(r0, r1):
            out[r] = c
        for o in range(group_o0[g0], group_o0[g0 + 1]):
            p = out_p[o]
            src = ST[out_to[o]]  # a row view: lets LLVM vectorise the loop
            for r in range(r0, r1):
                out[r] += p * src[r]
        for r in range(r0, r1):
            out[r] = mc + out[r]
        return
    for r in range(r0, r1):
        out[r] = np.inf
    for g in range(g0, g1):
        c = group_const[g]
        for r in range(r0, r1):
            gt[r] = c
        for o in range(group_o0[g], group_o0[g + 1]):
            p = out_p[o]
            src = ST[out_to[o]]
            for r in range(r0, r1):
                gt[r] += p * src[r]
        for r in range(r0, r1):
            if gt[r] < out[r]:
                out[r] = gt[r]
    for r in range(r0, r1):
        out[r] = mc + out[r]


@kernel(work=_per_candidate_work)
def score_candidates_full(t, plan, cand, start, E, out):
    """E(start) for each candidate switch by a full evaluation into ``E`` (``plan`` left unchanged).
    Releases the GIL, so callers spread candidates over threads (no OpenMP: fork stays safe)."""
    p = plan.copy()
    for c in range(cand.shape[0]):
        p[cand[c]] = 1
        evaluate(t, p, E)
        out[c] = E[start]
        p[cand[c]] = 0


@kernel(inline="always")
def _mode_row(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, i, c0, c1, acc, gt):
    """``ST[i, c0:c1]``: mode ``m``'s value in each column ``c0:c1``, from those columns of its
    successors' rows (:func:`_mode_value` per column, the same operations in the same order; one
    group takes no minimum). ``acc`` and ``gt`` are scratch (length >= ``c1 - c0``)."""
    g0 = mode_g0[m]
    g1 = mode_g0[m + 1]
    w = c1 - c0
    one = g1 - g0 == 1
    dst = acc if one else gt
    if not one:
        for c in range(w):
            acc[c] = np.inf
    for g in range(g0, g1):
        v = group_const[g]
        for c in range(w):
            dst[c] = v
        for o in range(group_o0[g], group_o0[g + 1]):
            p = out_p[o]
            to = out_to[o]
            for c in range(w):
                dst[c] += p * ST[to, c0 + c]
        if not one:
            for c in range(w):
                if gt[c] < acc[c]:
                    acc[c] = gt[c]
    mc = mode_cost[m]
    for c in range(w):
        ST[i, c0 + c] = mc + acc[c]


@kernel
def batch_rows(t, plan, colof, width, copies, pin, rows, ST, acc, gt):
    """The columns ``0:width`` of ``ST`` (N x C) recomputed at ``rows`` (ascending; the other rows are
    taken as given), a whole row of columns at a time, with the operations of :func:`evaluate` in the
    same order per column (so the same bits). Column ``j * copies + q`` holds the values of ``plan``
    with the candidate ``s`` of ``colof[s] == j`` switched to autonomous; with ``pin`` (length
    ``copies``, else empty) node 0 is worth ``pin[q]`` in copy ``q`` (the cut graph's restart node).
    ``acc`` and ``gt`` are scratch rows (length >= ``width``). ``ST`` is indexed by row and column,
    not through row views: a view costs a reference count, 3x the sweep's time on 10,000 nodes
    (measured)."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    pinned = pin.shape[0] > 0
    for k in range(rows.shape[0]):
        i = rows[k]
        if pinned and i == 0:
            for c in range(width):
                ST[i, c] = pin[c % copies]
            continue
        m = mode_man[i]
        if m < 0:
            for c in range(width):
                ST[i, c] = 0.0
            continue
        s = switch[i]
        if s >= 0 and plan[s] == 1:
            m = mode_auto[i]
        _mode_row(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, i, 0, width, acc, gt)
        if s >= 0 and plan[s] == 0 and colof[s] >= 0:  # the candidate's own columns: its autonomous mode
            c0 = colof[s] * copies
            _mode_row(mode_auto[i], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, i, c0, c0 + copies,
                      acc, gt)


@kernel(inline="always")
def group_value(g, group_const, group_o0, out_to, out_p, E):
    """The value of group ``g`` without the mode cost: ``const_g + sum_o p_o E(o.to)``."""
    v = group_const[g]
    for o in range(group_o0[g], group_o0[g + 1]):
        p = out_p[o]
        if p != 0.0:
            v += p * E[out_to[o]]
    return v


@kernel(inline="always")
def chosen_group(m, mode_g0, group_const, group_o0, out_to, out_p, E):
    """The group mode ``m`` follows: the first whose value ties the minimum (relative ``1e-9``)."""
    g0, g1 = mode_g0[m], mode_g0[m + 1]
    if g1 - g0 == 1:
        return g0
    if g1 - g0 == 2:  # each value once (the rule below, written out)
        v0 = group_value(g0, group_const, group_o0, out_to, out_p, E)
        v1 = group_value(g0 + 1, group_const, group_o0, out_to, out_p, E)
        best = np.inf
        if v0 < best:
            best = v0
        if v1 < best:
            best = v1
        if ties(v0, best):
            return g0
        return g0 + 1 if ties(v1, best) else g0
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


@kernel
def success_nodes(mode_auto, mode_man, switch, mode_g0, group_const, group_o0, out_to, out_p, plan, nodes, E, P):
    """``P``, the probability of reaching a goal, for the plan vector ``plan``, recomputed at ``nodes``
    (ascending; the other entries are taken as given), each node following its :func:`chosen_group`
    under the values ``E`` (acyclic graphs)."""
    for k in range(nodes.shape[0]):
        i = nodes[k]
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


@kernel
def success(mode_auto, mode_man, switch, mode_g0, group_const, group_o0, out_to, out_p, plan, E, P):
    """Fill ``P`` (length N): :func:`success_nodes` over every node."""
    success_nodes(mode_auto, mode_man, switch, mode_g0, group_const, group_o0, out_to, out_p, plan,
                  np.arange(P.shape[0]), E, P)


@kernel
def evaluate_success_nodes(t, plan, nodes, E, P):
    """``E`` (as :func:`evaluate`) and ``P`` (as :func:`success`, along the group :func:`chosen_group`
    picks) for ``plan``, recomputed at ``nodes`` (ascending; the other entries are taken as given) in
    one sweep (Eq. 3.8). Written out: as fast as ``evaluate`` for single-group modes (a helper
    returning both values made the sweep 3.5x slower, measured)."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for k in range(nodes.shape[0]):
        i = nodes[k]
        s = switch[i]
        m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
        if m < 0:
            E[i] = 0.0
            P[i] = 1.0
            continue
        g = mode_g0[m]
        if mode_g0[m + 1] - g == 1:
            v = group_const[g]
            pr = 0.0
            for o in range(group_o0[g], group_o0[g + 1]):
                q = out_p[o]
                to = out_to[o]
                v += q * E[to]
                pr += q * P[to]
            E[i] = mode_cost[m] + v
            P[i] = pr
            continue
        E[i] = _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)
        g = chosen_group(m, mode_g0, group_const, group_o0, out_to, out_p, E)
        pr = 0.0
        for o in range(group_o0[g], group_o0[g + 1]):
            pr += out_p[o] * P[out_to[o]]
        P[i] = pr


@kernel
def evaluate_success(t, plan, E, P):
    """:func:`evaluate_success_nodes` over every node: ``E`` and ``P`` of ``plan`` in one sweep."""
    evaluate_success_nodes(t, plan, np.arange(E.shape[0]), E, P)


@kernel
def ladder_success(t, order, start, nodes, first, E, P, out):
    """``P(goal)`` at ``start`` of every level of a greedy ladder (level ``L`` runs ``order[:L]``
    autonomously), kept in per-level rows ``E[L]``, ``P[L]`` as :func:`evaluate_success` gives them:
    levels below ``first`` are recomputed only at ``nodes`` (ascending: the nodes whose values may
    have changed, every ancestor of a changed node), the others in full (their plan is new)."""
    k = order.shape[0]
    n = E.shape[1]
    every = np.arange(n)
    plan = np.zeros(k, np.int8)
    for L in range(k + 1):
        if L > 0:
            plan[order[L - 1]] = 1
        evaluate_success_nodes(t, plan, nodes if L < first else every, E[L], P[L])
        out[L] = P[L, start]


# -- the fast JSON reader's raw arrays, laid out in evaluation order --------------------------------
@kernel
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
                if miss <= PROB_TOL:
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
