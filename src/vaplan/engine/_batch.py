"""Numba kernels for the analysis package (online ladder, sensitivity, Monte Carlo), over the flat
arrays of :class:`vaplan.engine.CompiledTask` (nodes in evaluation order: successors first), taken as
one :class:`~vaplan.engine._compiled.KernelArrays` ``t`` like the core's sweeps. They
live in the engine, which owns the cost kernels; callers reach them through
:mod:`vaplan.engine.kernels`.

They reuse the engine's per-node formula :func:`vaplan.engine._kernels._mode_value`
(``E_g(n) = mu + const_g + sum_o p_o E(o.to)``, ``E(n) = min_g E_g(n)``, Eq. 3.13-3.15), so a value
computed here is bit-for-bit the value a full recomputation by the core engine gives.
"""

from __future__ import annotations

import numpy as np

from vaplan.engine._jit import kernel, prange
from vaplan.engine._kernels import (
    _mode_vec,
    _rescore_subset,
    evaluate_subset,
    evaluate_success,
    relaxed_nodes,
    ties,
)
from vaplan.model._task import PROB_TOL


@kernel
def ancestors(pred_ptr, pred_idx, seeds, mark):
    """Indices (ascending = evaluation order) of ``seeds`` and all their ancestors.

    ``mark`` is a zeroed int8 scratch of length N; it is zeroed again on return.
    """
    n = mark.shape[0]
    stack = np.empty(n, np.int64)
    top = 0
    count = 0
    for k in range(seeds.shape[0]):
        s = seeds[k]
        if mark[s] == 0:
            mark[s] = 1
            stack[top] = s
            top += 1
            count += 1
    while top > 0:
        top -= 1
        u = stack[top]
        for q in range(pred_ptr[u], pred_ptr[u + 1]):
            w = pred_idx[q]
            if mark[w] == 0:
                mark[w] = 1
                stack[top] = w
                top += 1
                count += 1
    out = np.empty(count, np.int64)
    c = 0
    lo = n
    for k in range(seeds.shape[0]):
        if seeds[k] < lo:
            lo = seeds[k]
    for i in range(lo, n):  # ancestors come after their descendants
        if mark[i] == 1:
            out[c] = i
            c += 1
            mark[i] = 0
    return out


@kernel
def _argmin_candidates(C, L, plan, K):
    """The lead's tie rule: first (lowest index) remaining candidate unless a later one is
    lower by more than the relative tie tolerance."""
    best = -1
    for c in range(K):
        if plan[c] == 1:
            continue
        if best < 0:
            best = c
        elif C[L, c] < C[L, best] and not ties(C[L, c], C[L, best]):
            best = c
    return best


@kernel
def eval_rows(t, ST, nodes, r0, r1, plan_T, va, vm, gt):
    """Recompute ``ST[u, r0:r1]`` for every ``u`` in ``nodes`` (ascending); row ``r`` runs subtask
    ``s`` autonomously when ``plan_T[s, r] == 1``."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for k in range(nodes.shape[0]):
        u = nodes[k]
        mm = mode_man[u]
        row = ST[u]
        if mm < 0:
            for r in range(r0, r1):
                row[r] = 0.0
            continue
        s = switch[u]
        if s < 0:
            _mode_vec(mm, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, r0, r1, row, gt)
        else:
            _mode_vec(mm, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, r0, r1, vm, gt)
            _mode_vec(mode_auto[u], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, r0, r1, va, gt)
            bits = plan_T[s]
            for r in range(r0, r1):
                row[r] = va[r] if bits[r] == 1 else vm[r]


@kernel
def _level_rows(L, K):
    """First row of level ``L``'s candidates (row 0 is level 0's plan)."""
    return 1 + L * K - (L * (L - 1)) // 2


@kernel
def _setup_level(L, K, order, plan_T):
    """Row plans of level ``L``: ``plan_L`` (order[:L] autonomous) plus one remaining candidate each."""
    r0 = _level_rows(L, K)
    r1 = r0 + (K - L)
    for r in range(r0, r1):
        for s in range(K):
            plan_T[s, r] = 0
        for q in range(L):
            plan_T[order[q], r] = 1
    r = r0
    cand = np.empty(K - L, np.int64)
    used = np.zeros(K, np.int8)
    for q in range(L):
        used[order[q]] = 1
    j = 0
    for c in range(K):
        if used[c] == 0:
            plan_T[c, r] = 1
            cand[j] = c
            j += 1
            r += 1
    return r0, r1, cand


@kernel
def _choose(ST, start, r0, cand):
    """The lead's tie rule over candidates in ascending subtask order; returns the position."""
    best = 0
    for j in range(1, cand.shape[0]):
        a = ST[start, r0 + j]
        b = ST[start, r0 + best]
        if a < b and not ties(a, b):
            best = j
    return best


@kernel
def ladder_rows_build(t, L0, order, ST, plan_T, all_nodes, start, va, vm, gt):
    """(Re)build the ladder (Alg. 3.1) from level ``L0`` up, given ``order[:L0]``: for each level, all
    candidate rows over every node, then the greedy choice (Eq. 3.25)."""
    K = order.shape[0]
    if L0 == 0:
        eval_rows(t, ST, all_nodes, 0, 1, plan_T, va, vm, gt)
    for L in range(L0, K):
        r0, r1, cand = _setup_level(L, K, order, plan_T)
        eval_rows(t, ST, all_nodes, r0, r1, plan_T, va, vm, gt)
        order[L] = cand[_choose(ST, start, r0, cand)]


@kernel
def ladder_rows_update(t, order, ST, plan_T, D, all_nodes, start, va, vm, gt):
    """After parameter changes affecting nodes ``D`` (changed nodes and ancestors): recompute ``D`` in
    every row, re-take each level's choice, and rebuild above the first level whose choice changed."""
    K = order.shape[0]
    R = ST.shape[1]
    eval_rows(t, ST, D, 0, R, plan_T, va, vm, gt)
    used = np.zeros(K, np.int8)
    for L in range(K):
        r0 = _level_rows(L, K)
        cand = np.empty(K - L, np.int64)
        j = 0
        for c in range(K):
            if used[c] == 0:
                cand[j] = c
                j += 1
        best = cand[_choose(ST, start, r0, cand)]
        if best != order[L]:
            order[L] = best
            if L + 1 < K:
                ladder_rows_build(t, L + 1, order, ST, plan_T, all_nodes, start, va, vm, gt)
            return L
        used[best] = 1
    return K


@kernel
def ladder_rows_costs(ST, order, start, out):
    """E(start) of every level: level 0 is row 0, level L+1 the chosen candidate row of level L."""
    K = order.shape[0]
    out[0] = ST[start, 0]
    used = np.zeros(K, np.int8)
    for L in range(K):
        r = _level_rows(L, K)
        for c in range(order[L]):
            if used[c] == 0:
                r += 1
        out[L + 1] = ST[start, r]
        used[order[L]] = 1


@kernel
def ladder_update_lean(t, order, E, D, aff_ptr, aff_nodes, start, C, scratch):
    """As :func:`ladder_update` without candidate rows (for ladders too big to keep ``S``): each
    candidate is re-evaluated over its affected set in ``scratch``. Returns the first changed level."""
    K = order.shape[0]
    plan = np.zeros(K, np.int8)
    for L in range(K + 1):
        evaluate_subset(t, plan, D, E[L])
        if L == K:
            break
        scratch[:] = E[L, :]
        for c in range(K):
            if plan[c] == 1:
                continue
            C[L, c] = _rescore_subset(t, plan, c, aff_ptr, aff_nodes, start, E[L], scratch)
        best = _argmin_candidates(C, L, plan, K)
        if best != order[L]:
            return L
        plan[best] = 1
    return K


@kernel
def ladder_build_lean(t, L0, order, E, aff_ptr, aff_nodes, start, C, scratch):
    """:func:`ladder_build` without candidate rows."""
    K = order.shape[0]
    plan = np.zeros(K, np.int8)
    for L in range(L0):
        plan[order[L]] = 1
    for L in range(L0, K):
        scratch[:] = E[L, :]
        for c in range(K):
            if plan[c] == 1:
                continue
            C[L, c] = _rescore_subset(t, plan, c, aff_ptr, aff_nodes, start, E[L], scratch)
        best = _argmin_candidates(C, L, plan, K)
        order[L] = best
        plan[best] = 1
        E[L + 1, :] = E[L, :]
        evaluate_subset(t, plan, aff_nodes[aff_ptr[best]:aff_ptr[best + 1]], E[L + 1])


# -- value and directional derivative in one parameter (sensitivity) --------------------------------

@kernel
def _mode_value_dir(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E, Dv,
                    pm, pg, po, dconst, sdir):
    """(value, directional derivative) of mode ``m``; among groups tying in value the one with the
    smallest derivative wins (the directional derivative of a minimum)."""
    best = np.inf
    bestd = 0.0
    for g in range(mode_g0[m], mode_g0[m + 1]):
        v = group_const[g]
        d = sdir * dconst if g == pg else 0.0
        for o in range(group_o0[g], group_o0[g + 1]):
            v += out_p[o] * E[out_to[o]]
            d += out_p[o] * Dv[out_to[o]]
            if o == po:
                d += sdir * E[out_to[o]]
        if g == mode_g0[m] or (v < best and not ties(v, best)):
            best = v
            bestd = d
        elif ties(v, best):
            if v < best:
                best = v
            if d < bestd:
                bestd = d
    if m == pm:
        bestd += sdir
    return mode_cost[m] + best, bestd


@kernel
def eval_dir(t, plan, relaxed, nodes, E, Dv, pm, pg, po, dconst, sdir, start):
    """E(start) and its derivative in direction ``sdir`` (+1/-1) of one parameter, recomputing only
    ``nodes`` (the parameter's node and its ancestors, ascending) in the scratch ``E``/``Dv``.

    The parameter is located by ``pm`` (a mode whose cost it is, else -1), ``pg`` (the group whose
    constant it changes, else -1; ``dconst`` = d const_g / d theta) and ``po`` (the outcome whose p it
    is, else -1). ``relaxed`` = 1 takes the cheaper mode at every switchable node (the Bellman
    optimum), else ``plan``'s modes.
    """
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    for k in range(nodes.shape[0]):
        i = nodes[k]
        s = switch[i]
        if mode_man[i] < 0:
            E[i] = 0.0
            Dv[i] = 0.0
            continue
        if s < 0 or relaxed == 0:
            m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
            v, d = _mode_value_dir(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E, Dv,
                                   pm, pg, po, dconst, sdir)
        else:
            va, da = _mode_value_dir(mode_auto[i], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E,
                                     Dv, pm, pg, po, dconst, sdir)
            vm, dm = _mode_value_dir(mode_man[i], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E,
                                     Dv, pm, pg, po, dconst, sdir)
            if ties(va, vm):
                v = min(va, vm)
                d = min(da, dm)
            elif va < vm:
                v, d = va, da
            else:
                v, d = vm, dm
        E[i] = v
        Dv[i] = d
    return E[start], Dv[start]


# -- batch evaluation over parameter samples (uncertainty) -------------------------------------------

@kernel(parallel=True)
def sample_costs(t, plans, start, n_nodes, out, best_relaxed, relaxed_choice, success_out):
    """For every sample ``s`` (``t`` is a :class:`~vaplan.engine.KernelArrays` whose ``mode_cost``,
    ``group_const`` and ``out_p`` hold one row per sample): E(start) of
    each plan (rows of ``plans``) into ``out[s, j]`` and its probability of reaching a goal (each node
    following its :func:`~vaplan.engine._kernels.chosen_group`) into ``success_out[s, j]``, and the
    Bellman-relaxed optimum into ``best_relaxed[s]`` with the chosen mode per switchable subtask in
    ``relaxed_choice[s]`` (meaningful when every subtask labels one switchable node). Acyclic graphs."""
    mode_auto, mode_man, switch, mode_cost_s, mode_g0, group_const_s, group_o0, out_to, out_p_s = t
    S = mode_cost_s.shape[0]
    P = plans.shape[0]
    free = np.full(max(1, relaxed_choice.shape[1]), -1, np.int8)
    every = np.arange(n_nodes)
    for s in prange(S):
        E = np.empty(n_nodes)
        Pr = np.empty(n_nodes)
        mc = mode_cost_s[s]
        gc = group_const_s[s]
        op = out_p_s[s]
        ts = (mode_auto, mode_man, switch, mc, mode_g0, gc, group_o0, out_to, op)
        for j in range(P):
            evaluate_success(ts, plans[j], E, Pr)
            out[s, j] = E[start]
            success_out[s, j] = min(1.0, max(0.0, Pr[start]))
        choice = np.empty(n_nodes, np.int8)
        relaxed_nodes(ts, free, every, E, choice)
        for i in range(n_nodes):
            if switch[i] >= 0:
                relaxed_choice[s, switch[i]] = choice[i]
        best_relaxed[s] = E[start]


@kernel(parallel=True)
def group_constants(out_p_s, out_cost_s, group_fail_s, group_o0, fail_out, out):
    """``const_g = sum_o p_o c_o + max(0, 1 - sum_o p_o) * failure_cost`` per sample and group, the
    sums over the group's outcomes but its failure transition ``fail_out[g]`` (``-1``: none), as
    :func:`vaplan.engine.compile_task` folds them."""
    S = out_p_s.shape[0]
    G = group_o0.shape[0] - 1
    for s in prange(S):
        for g in range(G):
            psum = 0.0
            c = 0.0
            fo = fail_out[g]
            for o in range(group_o0[g], group_o0[g + 1]):
                if o != fo:
                    psum += out_p_s[s, o]
                    c += out_p_s[s, o] * out_cost_s[s, o]
            miss = 1.0 - psum
            out[s, g] = c + (miss if miss > PROB_TOL else 0.0) * group_fail_s[s, g]
