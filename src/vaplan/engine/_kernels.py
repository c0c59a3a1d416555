"""Compiled (Numba) kernels over :class:`~vaplan.engine._compiled.CompiledTask` arrays.

Each is a plain loop over nodes in evaluation order (successors first), so each node is visited once:
``E_g(n) = mu + const_g + sum_o p_o E(o.to)``, ``E(n) = min_g E_g(n)`` (Eq. 3.13-3.15).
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
def evaluate(mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, plan, E):
    """Fill ``E`` (length N) for the plan vector ``plan`` (1 = autonomous per switchable subtask)."""
    for i in range(E.shape[0]):
        s = switch[i]
        m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
        if m < 0:
            E[i] = 0.0
        else:
            E[i] = _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)


@nb.njit(**_JIT)
def evaluate_subset(mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, plan, nodes, E):
    """Recompute ``E`` only at ``nodes`` (ascending indices); the other entries are taken as given."""
    for k in range(nodes.shape[0]):
        i = nodes[k]
        s = switch[i]
        m = mode_auto[i] if (s >= 0 and plan[s] == 1) else mode_man[i]
        if m < 0:
            E[i] = 0.0
        else:
            E[i] = _mode_value(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, E)


@nb.njit(**_JIT)
def ladder_step(mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p,
                plan, cand, aff_ptr, aff_nodes, start, E, scratch, out):
    """For each candidate subtask ``cand[c]``, E(start) with it switched to autonomous.

    Only the candidate's affected nodes ``aff_nodes[aff_ptr[s]:aff_ptr[s+1]]`` (its nodes and their
    ancestors reachable from start, ascending) are recomputed, in ``scratch`` (a copy of ``E``),
    which is restored afterwards.
    """
    for c in range(cand.shape[0]):
        s = cand[c]
        a0, a1 = aff_ptr[s], aff_ptr[s + 1]
        if a1 == a0:
            out[c] = E[start]
            continue
        plan[s] = 1
        evaluate_subset(mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p,
                        plan, aff_nodes[a0:a1], scratch)
        out[c] = scratch[start]
        plan[s] = 0
        for k in range(a0, a1):
            scratch[aff_nodes[k]] = E[aff_nodes[k]]


@nb.njit(**_JIT)
def relaxed(mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, decided, E, choice):
    """Lower bound: decided switches (0/1) fixed, undecided (-1) chosen per node (min over modes).

    ``choice[i]`` gets the mode used at switchable node ``i`` (1 autonomous, 0 manual; manual on ties).
    """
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
def exhaustive(mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, K, start, E):
    """Evaluate all 2^K plans; return (best cost, best mask, first in mask order among ties)."""
    plan = np.zeros(K, np.int8)
    best = np.inf
    best_mask = 0
    for mask in range(1 << K):
        for k in range(K):
            plan[k] = (mask >> k) & 1
        evaluate(mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, plan, E)
        v = E[start]
        if mask == 0 or v < best - 1e-9 * max(abs(v), abs(best)):
            best = v
            best_mask = mask
    return best, best_mask
