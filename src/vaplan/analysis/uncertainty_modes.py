"""Uncertainty propagation on a task with modes of its own (:func:`vaplan.analysis.uncertainty`
calls it): the posteriors of :mod:`vaplan.analysis.uncertainty` over the parameters of every mode of
every node, each sample evaluated for the plans of the point-estimate generalised ladder and optimum.

- **Samples.** Every mode of every node is drawn (the Dirichlet and Gamma rules of
  :mod:`vaplan.analysis.uncertainty`), in the layout of :func:`vaplan.engine._modes.compile_modes`.
- **Levels.** Per level of the point-estimate ladder (:func:`vaplan.planners.modes.mode_ladder`),
  the bands of E(start) and of the success probability of its plan, the share of samples in which it
  is the cheapest level (ties: the highest level) and the share in which it finishes.
- **Plans.** When every subtask with a choice labels one node and the graph has no loops, the exact
  optimum of each sample is its per-node relaxation (each such node takes its cheapest offered mode,
  the lower degree on ties within the tie rule): ``p_plan_optimal`` maps each optimal modes plan to
  its share of samples, and ``expected_regret`` is the mean of E(point-estimate optimum's plan) -
  E(sample optimum). Otherwise both are ``None`` (the optimum over the product of the modes per
  sample is not searched).
- Graphs with loops: each sample's arrays take the compiled task's place and the loop solver prices
  every plan (an infinite E where the plan never finishes, as for two modes).
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.engine import kernels as AK
from vaplan.engine._jit import kernel, prange
from vaplan.engine._kernels import _mode_value, evaluate_success, ties
from vaplan.model import Task, plan_autonomous

__all__ = ["uncertainty_modes"]


@kernel(parallel=True)
def _sample_plans(mode_cost_s, group_const_s, out_p_s, mode_g0, group_o0, out_to, plan_modes, noswitch, start,
                  out, success_out):
    """Per sample ``s`` and plan ``j`` (``plan_modes[j]``: the flat mode each node runs, ``-1`` at
    goals): E(start) into ``out[s, j]`` and P(reach a goal) into ``success_out[s, j]`` (acyclic)."""
    S = mode_cost_s.shape[0]
    n = plan_modes.shape[1]
    none = np.zeros(0, np.int8)
    for s in prange(S):
        E = np.empty(n)
        Pr = np.empty(n)
        for j in range(plan_modes.shape[0]):
            pm = plan_modes[j]
            ts = (pm, pm, noswitch, mode_cost_s[s], mode_g0, group_const_s[s], group_o0, out_to, out_p_s[s])
            evaluate_success(ts, none, E, Pr)
            out[s, j] = E[start]
            success_out[s, j] = min(1.0, max(0.0, Pr[start]))


@kernel(parallel=True)
def _sample_relaxed(mode_cost_s, group_const_s, out_p_s, mode_g0, group_o0, out_to, opt_ptr, opt_modes, start,
                    best, choice):
    """Per sample ``s``: the per-node relaxation (node ``i`` takes the cheapest of the flat modes
    ``opt_modes[opt_ptr[i]:opt_ptr[i + 1]]``, listed in tie order: the first within the tie rule
    wins; none at goals) into ``best[s]``, the flat mode chosen at each node into ``choice[s]``."""
    S = mode_cost_s.shape[0]
    n = opt_ptr.shape[0] - 1
    for s in prange(S):
        E = np.empty(n)
        mc, gc, op = mode_cost_s[s], group_const_s[s], out_p_s[s]
        for i in range(n):
            a, b = opt_ptr[i], opt_ptr[i + 1]
            if a == b:
                E[i] = 0.0
                choice[s, i] = -1
                continue
            bv = np.inf
            bm = opt_modes[a]
            for q in range(a, b):
                m = opt_modes[q]
                v = _mode_value(m, mc, mode_g0, gc, group_o0, out_to, op, E)
                if v < bv and not ties(v, bv):
                    bv, bm = v, m
            E[i] = bv
            choice[s, i] = bm
        best[s] = E[start]


def uncertainty_modes(task: Task, *, samples: int, seed: int, chunk: int):
    """:func:`vaplan.analysis.uncertainty` on a task with modes of its own (module docstring)."""
    from vaplan.analysis._parametric import plan_value
    from vaplan.analysis.uncertainty import (
        BATCH_BYTES,
        UncertaintyResult,
        _draw,
        _level_stats,
        _posterior,
    )
    from vaplan.engine._modes import compile_modes
    from vaplan.planners.modes import mode_ladder, mode_optimum

    mc = compile_modes(task)
    base = mc.base
    ladder = mode_ladder(task)
    best = mode_optimum(task)
    plans = [mc.plan_index(lv.modes) for lv in ladder] + [mc.plan_index(best["modes"])]
    plan_modes = np.ascontiguousarray(np.stack([mc.node_modes(p) for p in plans]).astype(np.int64))
    n_plans = len(plans)
    noswitch = np.full(base.n_nodes, -1, np.int64)
    one_node = [np.flatnonzero(mc.node_sub == s) for s in range(mc.k)]
    decomposable = not base.cyclic and all(len(at) == 1 for at in one_node)
    if decomposable:  # per node, its flat modes in tie order (degree, then declaration)
        rank = {m: (task.modes[m], j) for j, m in enumerate(task.modes)}
        ptr: list[int] = [0]
        flat: list[int] = []
        for i, nid in enumerate(base.ids):
            node = task.nodes[nid]
            if mc.table[i, 0] >= 0:
                names = list(node.modes)
                first = int(mc.table[i].min())
                order = sorted(range(len(names)), key=lambda q: rank.get(names[q], (0.0, 0)))
                flat.extend(first + q for q in order)
            ptr.append(len(flat))
        opt_ptr, opt_modes = np.array(ptr, np.int64), np.array(flat, np.int64)
        flat_mode = {}  # flat mode at a subtask's node -> the declared mode it is
        for s, at in enumerate(one_node):
            i = int(at[0])
            for j, name in enumerate(mc.modes):
                if mc.offers[s, j] and mc.table[i, j] >= 0 and name in task.nodes[base.ids[i]].modes:
                    flat_mode[int(mc.table[i, j])] = name
    C = np.empty((samples, n_plans))
    SP = np.empty((samples, n_plans))
    R = np.empty(samples)
    CH: list[np.ndarray] = []
    width = _posterior(task, base.ids, every_mode=True).width
    chunk = max(1, min(chunk, BATCH_BYTES // (8 * width)))
    done = sub = 0
    while done < samples:
        m = min(chunk, samples - done)
        mcost, op, oc, gf = _draw(task, base.ids, m, seed * 1_000_003 + sub, every_mode=True)
        gc = np.empty((m, len(base.group_const)))
        AK.group_constants(op, oc, gf, base.group_o0, base.fail_out, gc)
        if base.cyclic:
            for r in range(m):
                for j, p in enumerate(plans):
                    ct = mc.compiled(p).repriced(mode_cost=mcost[r], group_const=gc[r], out_p=op[r])
                    C[done + r, j], SP[done + r, j] = plan_value(ct, np.zeros(mc.k, np.int8))
        else:
            _sample_plans(mcost, gc, op, base.mode_g0, base.group_o0, base.out_to, plan_modes, noswitch, base.start,
                          C[done:done + m], SP[done:done + m])
            if decomposable:
                ch = np.empty((m, base.n_nodes), np.int64)
                _sample_relaxed(mcost, gc, op, base.mode_g0, base.group_o0, base.out_to, opt_ptr, opt_modes,
                                base.start, R[done:done + m], ch)
                CH.append(ch[:, [int(at[0]) for at in one_node]] if mc.k else np.zeros((m, 0), np.int64))
        done += m
        sub += 1
    level_costs = C[:, :-1]
    p_level, bands = _level_stats(level_costs, samples)
    p_plan = regret = None
    if decomposable:
        H = np.vstack(CH)
        keys, counts = np.unique(H, axis=0, return_counts=True)
        p_plan = {}
        for key, c in sorted(zip(keys.tolist(), counts, strict=True), key=lambda kc: -kc[1]):
            plan = tuple((mc.subtasks[s], flat_mode[int(f)]) for s, f in enumerate(key))
            p_plan[plan] = float(c) / samples
        regret = float(np.mean(C[:, -1] - R))
        if not math.isfinite(regret):
            regret = math.inf
    return UncertaintyResult(samples, tuple(lv.autonomous for lv in ladder), bands, p_level, p_plan, regret,
                               level_costs, SP[:, :-1], level_modes=tuple(dict(lv.modes) for lv in ladder),
                               autonomous_of=lambda plan: plan_autonomous(task, dict(plan)))
