"""The graph cut at the start: restarts and retries in place in closed form.

When a graph's only loops are restarts (edges back to the start) and retries in place (a node's
self-loop), cutting every edge into the start leaves a graph without loops once each retry is folded
into its group: a group that retries with probability ``s`` costs ``(mu + c) / (1 - s)`` and leads on
with ``p / (1 - s)``. On the cut graph a new fixed node (index 0, no outcomes) stands for
``x = E(start)`` where the restarts went; under any plan with single-group modes ``E(start) = f(x)``
is affine, so ``f(0) = a`` and ``f(X) = a + b X`` give ``E(start) = a / (1 - b)`` (``b`` is the
probability of restarting before the task ends). The ladder (:mod:`vaplan.engine._scorer`) and the
online planner score candidates on the cut with the acyclic kernels.
"""

from __future__ import annotations

import numpy as np

from vaplan.engine._compiled import CompiledTask

__all__ = ["restart_layout", "restart_values", "restart_cut", "CUT_MARGIN"]

#: On the cut graph a plan costs ``a / (1 - b)``, which loses about ``eps / (1 - b)`` (relative); a
#: plan with ``1 - b`` below this takes its cost and success probability from the loop solver instead.
CUT_MARGIN = 1e-3


def _group_nodes(ct: CompiledTask) -> np.ndarray:
    """The node each group belongs to (every mode having one group)."""
    gnode = np.full(len(ct.group_const), -1, np.int64)
    for modes in (ct.mode_auto, ct.mode_man):
        live = np.flatnonzero(modes >= 0)
        gnode[ct.mode_g0[modes[live]]] = live
    return gnode


def restart_layout(ct: CompiledTask, *, drop_zero: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Which outcomes :func:`restart_cut` folds and which it keeps, when the cut exists.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    drop_zero : bool, default True
        Leave out outcomes of probability 0 (what :func:`restart_cut` does). ``False`` keeps them
        (retries in place are then found by their target alone): a layout that stays valid while
        probabilities change, for callers that patch the cut's arrays.

    Returns
    -------
    (owner, retry, keep) or None
        Per outcome of ``ct``: its group, whether it is a retry in place, whether the cut keeps it;
        ``None`` when a mode has several groups, there are no nodes, or a loop other than restarts
        and retries in place remains (a kept outcome to a node at or after its own, other than the
        start, in the evaluation order).
    """
    if ct.n_nodes == 0 or (np.diff(ct.mode_g0) != 1).any():
        return None
    n_groups = len(ct.group_const)
    owner = np.repeat(np.arange(n_groups), np.diff(ct.group_o0))
    src = _group_nodes(ct)[owner]
    to, p = ct.out_to, ct.out_p
    retry = (to == src) & (to != ct.start)
    live = np.ones(len(to), bool) if not drop_zero else p > 0
    if drop_zero:
        retry &= live
    keep = ~retry & live
    if ((to >= src) & (to != ct.start) & keep).any():
        return None
    return owner, retry, (~retry if not drop_zero else keep)


def restart_values(ct: CompiledTask, owner: np.ndarray, retry: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                                     np.ndarray]:
    """The values :func:`restart_cut` gives its groups and outcomes, retries in place folded.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    owner, retry : numpy.ndarray
        From :func:`restart_layout`.

    Returns
    -------
    retry_mass : numpy.ndarray
        Per group, the probability ``s`` of its retries in place (the cut exists only if all are < 1).
    group_const : numpy.ndarray
        Per group, ``(mu + c) / (1 - s) - mu`` where ``s > 0``, else its constant ``c``.
    out_p : numpy.ndarray
        Per outcome of ``ct``, ``p / (1 - s)`` (the cut keeps those :func:`restart_layout` keeps).
    """
    n_groups = len(ct.group_const)
    p = ct.out_p
    s_mass = np.bincount(owner[retry], weights=p[retry], minlength=n_groups)
    gmode = np.repeat(np.arange(len(ct.mode_cost)), np.diff(ct.mode_g0))
    mu = ct.mode_cost[gmode]
    with np.errstate(divide="ignore", invalid="ignore"):  # a group that only retries itself: no cut
        scale = 1.0 / (1.0 - s_mass)
        const = np.where(s_mass > 0, (mu + ct.group_const) * scale - mu, ct.group_const)
        return s_mass, const, p * scale[owner]


def restart_cut(ct: CompiledTask, *, drop_zero: bool = True) -> CompiledTask | None:
    """The graph with loops cut at the start, when its only loops are restarts and retries in place.

    Every edge into the start goes to a new fixed node (index 0, no outcomes) whose cost stands for
    ``x = E(start)``; a retry in place (a self-loop with probability ``s``) is folded into its group
    (its constant becomes ``(mu + c) / (1 - s) - mu``, its other outcomes scaled by ``1 / (1 - s)``).
    The result has no loops, so under any plan ``E(start) = f(x)`` with ``f`` affine (single-group
    modes): two evaluations give ``f`` and ``E(start) = f(0) / (1 - f'(x))``.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    drop_zero : bool, default True
        See :func:`restart_layout`.

    Returns
    -------
    CompiledTask or None
        The cut graph (nodes shifted by one; the start is ``ct.start + 1``), or ``None`` when another
        loop remains, a mode has several groups or a group only retries itself.
    """
    layout = restart_layout(ct, drop_zero=drop_zero)
    if layout is None:
        return None
    owner, retry, keep = layout
    s_mass, const, out_p = restart_values(ct, owner, retry)
    if (s_mass >= 1.0).any():
        return None
    n_modes = len(ct.mode_cost)
    n_groups = len(ct.group_const)
    new_to = np.where(ct.out_to == ct.start, -1, ct.out_to) + 1
    counts = np.bincount(owner[keep], minlength=n_groups)
    group_o0 = np.zeros(n_groups + 2, np.int64)
    np.cumsum(counts, out=group_o0[1:n_groups + 1])
    group_o0[-1] = group_o0[-2]
    return CompiledTask(
        ids=("<restart>", *ct.ids), index={}, start=ct.start + 1, switchable=ct.switchable,
        mode_auto=np.concatenate([[n_modes], ct.mode_auto]).astype(np.int64),
        mode_man=np.concatenate([[n_modes], ct.mode_man]).astype(np.int64),
        switch=np.concatenate([[-1], ct.switch]).astype(np.int64),
        mode_cost=np.append(ct.mode_cost, 0.0), mode_g0=np.append(ct.mode_g0, ct.mode_g0[-1] + 1),
        group_const=np.append(const, 0.0), group_o0=group_o0, out_to=new_to[keep],
        out_p=out_p[keep], fail_out=np.full(n_groups + 1, -1, np.int64), cyclic=False)
