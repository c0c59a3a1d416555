"""Modes plans on the engine: a task with any number of modes, laid out once as flat arrays.

:class:`ModesCompiled` holds every mode of every node in the layout of
:class:`~vaplan.engine.CompiledTask` (nodes in evaluation order, each node's modes in its own
order) and, per node and declared mode, the flat mode the node runs when its subtask's plan mode is
that mode (:func:`vaplan.model.resolve`, the nearest degree). A modes plan is then a choice of one
flat mode per node: :meth:`ModesCompiled.compiled` makes the two-mode compiled task whose manual
modes are one plan and whose autonomous modes are another, which the engine's evaluators and ladder
scorer take as they are (its all-manual plan is the first, switching subtask ``s`` gives the
second's mode at ``s``'s nodes).

The generalised ladder's candidates (a subtask and a mode of higher degree) are scored on graphs
without loops by :class:`PairBlocks` (every candidate afresh each level, in blocks of columns that
stay in the CPU's cache) or :class:`PairColumns` (every candidate's column kept across levels,
recomputed at the rows a step changes), with the operations of a full evaluation per candidate.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vaplan.engine import _kernels as K
from vaplan.engine._compiled import CompiledTask, _FlatModes
from vaplan.engine._jit import kernel
from vaplan.engine._kernels import _mode_row
from vaplan.model import Task, choices, lowest_mode, resolve

__all__ = ["ModesCompiled", "PairBlocks", "PairColumns", "compile_modes"]


@dataclass(frozen=True, eq=False)
class ModesCompiled:
    """A task's modes as flat arrays (module docstring).

    Attributes
    ----------
    base : CompiledTask
        Every mode of every node; ``mode_auto``/``mode_man`` are the lowest-degree plan's.
    table : numpy.ndarray
        int64 ``(nodes, declared modes)``: the flat mode node ``i`` runs when its subtask is at
        declared mode ``j`` (``-1`` at goals).
    node_sub : numpy.ndarray
        int64 per node: its subtask's index in :attr:`subtasks`, ``-1`` when it has no choice.
    subtasks : tuple of str
        The subtasks with choices (:func:`vaplan.model.choices`), declaration order.
    modes : tuple of str
        The declared modes, declaration order.
    degree : numpy.ndarray
        float64 per declared mode: its autonomy degree.
    offers : numpy.ndarray
        bool ``(subtasks, modes)``: whether the mode is one of the subtask's choices.
    """

    base: CompiledTask
    table: np.ndarray
    node_sub: np.ndarray
    subtasks: tuple[str, ...]
    modes: tuple[str, ...]
    degree: np.ndarray
    offers: np.ndarray

    @property
    def k(self) -> int:
        return len(self.subtasks)

    def plan_index(self, plan: Mapping[str, str]) -> np.ndarray:
        """A modes plan as mode indices over :attr:`subtasks` (a subtask it does not name at the
        lowest-degree mode)."""
        pos = {m: j for j, m in enumerate(self.modes)}
        low = pos[self._lowest]
        return np.array([pos[plan.get(s, self.modes[low])] for s in self.subtasks], np.int64)

    def plan_of(self, index: np.ndarray) -> dict[str, str]:
        """Mode indices over :attr:`subtasks` as a modes plan."""
        return {s: self.modes[int(j)] for s, j in zip(self.subtasks, index, strict=True)}

    @property
    def _lowest(self) -> str:
        low = float(self.degree.min())
        return next(m for m, d in zip(self.modes, self.degree, strict=True) if d == low)

    def node_modes(self, index: np.ndarray) -> np.ndarray:
        """The flat mode each node runs under the plan ``index`` (``-1`` at goals)."""
        if not self.k:
            return self.table[:, 0].copy()
        col = np.where(self.node_sub >= 0, index[np.maximum(self.node_sub, 0)], 0)
        return self.table[np.arange(self.table.shape[0]), col]

    def compiled(self, manual: np.ndarray, autonomous: np.ndarray | None = None,
                 among: np.ndarray | None = None) -> CompiledTask:
        """The two-mode compiled task whose all-manual plan is the plan ``manual`` and whose subtask
        ``s`` switched runs ``autonomous``'s mode at ``s``'s nodes (switchable over :attr:`subtasks`
        at the nodes where the two differ; with ``among``, over those subtask indices only, in that
        order)."""
        man = self.node_modes(manual)
        if autonomous is None:
            auto = man
            switch = np.full(len(man), -1, np.int64)
            names = self.subtasks
        else:
            auto = self.node_modes(autonomous)
            sub = self.node_sub
            names = self.subtasks
            if among is not None:
                pos = np.full(self.k + 1, -1, np.int64)
                pos[np.asarray(among, np.int64)] = np.arange(len(among))
                sub = pos[np.where(sub >= 0, sub, self.k)]
                names = tuple(self.subtasks[int(i)] for i in among)
            switch = np.where(auto != man, sub, -1).astype(np.int64)
        ct = dataclasses.replace(self.base, mode_auto=man if autonomous is None else auto, mode_man=man,
                                 switch=switch, switchable=names)
        if self.base.cyclic:  # the solve units of the graph of every mode (as a two-mode task's are)
            ct.__dict__["loops"] = self.loops
        return ct

    @cached_property
    def loops(self):
        """The loop solver's units of the graph through every mode of every node: what
        :attr:`CompiledTask.loops` is on a two-mode task (the union of its two modes), shared by
        every plan's compiled task (a plan's graph is a part of it)."""
        from vaplan.engine._ssp import LoopStructure, _build_structure, _successors

        b = self.base
        n = b.n_nodes
        first = np.full(n, -1, np.int64)  # a node's modes are consecutive: one "mode" spanning all
        last = np.full(n, -1, np.int64)
        for i in range(n):
            row = self.table[i]
            if row[0] >= 0:
                first[i], last[i] = row.min(), row.max()
        live = first >= 0
        # _successors reads mode m's groups as mode_g0[m]:mode_g0[m + 1]: node i as the one "mode" 2 i
        # whose groups are those of all its modes
        g0 = np.zeros(2 * n + 1, np.int64)
        g0[0:2 * n:2] = np.where(live, b.mode_g0[np.maximum(first, 0)], 0)
        g0[1:2 * n + 1:2] = np.where(live, b.mode_g0[np.maximum(last, 0) + 1], 0)
        spans = np.where(live, 2 * np.arange(n), -1).astype(np.int64)
        ptr, succ = _successors(spans, spans, g0, b.group_o0, b.out_to)
        from vaplan.engine._ssp import DENSE_MAX, F_MAX

        return LoopStructure(*_build_structure(ptr, succ, DENSE_MAX, F_MAX))

    def evaluate(self, index: np.ndarray, *, success: bool = True) -> tuple[float, float]:
        """``(E(start), P(reach a goal))`` of the plan ``index`` (``P`` is ``nan`` without
        ``success``)."""
        from vaplan.engine import evaluate_costs, evaluate_plan

        ct = self.compiled(index)
        zero = np.zeros(self.k, np.int8)
        if not success:
            return float(evaluate_costs(ct, zero)[ct.start]), float("nan")
        E, P = evaluate_plan(ct, zero)
        return float(E[ct.start]), float(P[ct.start])


def compile_modes(task: Task) -> ModesCompiled:
    """Lay ``task``'s modes out for modes plans (module docstring); kept with the task.

    Examples
    --------
    >>> from vaplan.engine._modes import compile_modes
    >>> from vaplan.testing import toy_task
    >>> mc = compile_modes(toy_task())
    >>> mc.subtasks, mc.modes
    (('locate', 'grasp'), ('manual', 'autonomous'))
    """
    return task.cached("compiled_modes", lambda: _compile_modes(task))


def _compile_modes(task: Task) -> ModesCompiled:
    order = task.topological_order[::-1]
    index = {nid: i for i, nid in enumerate(order)}
    flat = _FlatModes(index)
    names = tuple(task.modes)
    ch = choices(task)
    subtasks = tuple(ch)
    sub_pos = {s: i for i, s in enumerate(subtasks)}
    n = len(order)
    table = np.full((n, len(names)), -1, np.int64)
    node_sub = np.full(n, -1, np.int64)
    for i, nid in enumerate(order):
        node = task.nodes[nid]
        if node.kind == "goal":
            continue
        flat_of = {m: flat.add(mode) for m, mode in node.modes.items()}
        if node.kind == "fixed":
            table[i, :] = flat_of["fixed"]
            continue
        for j, m in enumerate(names):
            table[i, j] = flat_of[resolve(task, node, m)]
        if len(node.modes) > 1:
            node_sub[i] = sub_pos[node.subtask or ""]
    degree = np.array([task.modes[m] for m in names], np.float64)
    offers = np.array([[m in ch[s] for m in names] for s in subtasks], bool).reshape(len(subtasks), len(names))
    low = names.index(lowest_mode(task))
    col = np.where(node_sub >= 0, low, 0)
    man = table[np.arange(n), col] if n else np.zeros(0, np.int64)
    base = CompiledTask(ids=tuple(order), index=index, start=index[task.start], switchable=(),
                        mode_auto=man, mode_man=man.copy(), switch=np.full(n, -1, np.int64), **flat.arrays(),
                        cyclic=task.cyclic)
    return ModesCompiled(base, table, node_sub, subtasks, names, degree, offers)


# -- the generalised ladder's candidate columns ------------------------------------------------------
@kernel
def _union_reach(lo, hi, mode_g0, group_o0, out_to, start, reach):
    """Mark the nodes reachable from ``start`` through any mode of any node (node ``i``'s modes are
    the flat modes ``lo[i]..hi[i]``, ``lo[i] < 0`` at goals): a superset of every plan's."""
    reach[:] = 0
    reach[start] = 1
    for i in range(start, -1, -1):
        if reach[i] == 0 or lo[i] < 0:
            continue
        for g in range(mode_g0[lo[i]], mode_g0[hi[i] + 1]):
            for o in range(group_o0[g], group_o0[g + 1]):
                reach[out_to[o]] = 1


@kernel
def _changed_rows(lo, hi, mode_g0, group_o0, out_to, reach, changed, mark):
    """The reached nodes whose values may change when the nodes with ``changed[i] == 1`` change:
    those nodes and their ancestors through any mode, ascending (``mark`` is scratch)."""
    n = changed.shape[0]
    total = 0
    for i in range(n):
        hit = 0
        if reach[i] == 1:
            if changed[i] == 1:
                hit = 1
            elif lo[i] >= 0:
                for g in range(mode_g0[lo[i]], mode_g0[hi[i] + 1]):
                    for o in range(group_o0[g], group_o0[g + 1]):
                        if mark[out_to[o]] == 1:
                            hit = 1
                            break
                    if hit:
                        break
        mark[i] = hit
        total += hit
    rows = np.empty(total, np.int64)
    j = 0
    for i in range(n):
        if mark[i] == 1:
            rows[j] = i
            j += 1
    return rows


@kernel
def _pair_rows(t, node_sub, table, colof, width, rows, ST, acc, gt):
    """The columns ``0:width`` of ``ST`` (N x C) recomputed at ``rows`` (ascending; the other rows
    taken as given), a row of columns at a time with the operations of a full evaluation in the same
    order per column (so the same bits; :func:`~vaplan.engine._kernels.batch_rows` for two modes; the rows' modes by
    :func:`~vaplan.engine._kernels._mode_row`).
    ``t``'s ``mode_man`` is the flat mode each node runs under the current plan; column ``c`` holds
    the values of that plan with the subtask ``s`` of ``colof[s, j] == c`` at declared mode ``j``
    (its nodes running ``table[i, j]``)."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    n_modes = table.shape[1]
    for k in range(rows.shape[0]):
        i = rows[k]
        m = mode_man[i]
        if m < 0:
            for c in range(width):
                ST[i, c] = 0.0
            continue
        _mode_row(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, i, 0, width, acc, gt)
        s = node_sub[i]
        if s < 0:
            continue
        for j in range(n_modes):
            c = colof[s, j]
            if c >= 0 and table[i, j] != m:  # the pair's own column: its mode at this node
                _mode_row(table[i, j], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, ST, i, c, c + 1,
                          acc, gt)


@kernel
def _pair_blocks(t, node_sub, table, colof, width, rows, start, buf, acc, gt, out):
    """E(start) of every candidate column ``0:width`` (:func:`_pair_rows`'s columns) into ``out``,
    computed afresh over ``rows`` (every row some mode reaches, ascending) in blocks of
    ``buf.shape[1]`` columns: a block's values (N x block doubles) stay in the CPU's cache, where
    stored columns of every candidate would stream through memory at every level. The operations
    of a full evaluation per column, in the same order (the same bits)."""
    mode_auto, mode_man, switch, mode_cost, mode_g0, group_const, group_o0, out_to, out_p = t
    n_modes = table.shape[1]
    B = buf.shape[1]
    for c0 in range(0, width, B):
        c1 = min(width, c0 + B)
        w = c1 - c0
        for k in range(rows.shape[0]):
            i = rows[k]
            m = mode_man[i]
            if m < 0:
                for c in range(w):
                    buf[i, c] = 0.0
                continue
            _mode_row(m, mode_cost, mode_g0, group_const, group_o0, out_to, out_p, buf, i, 0, w, acc, gt)
            s = node_sub[i]
            if s < 0:
                continue
            for j in range(n_modes):
                c = colof[s, j]
                if c >= c0 and c < c1 and table[i, j] != m:
                    _mode_row(table[i, j], mode_cost, mode_g0, group_const, group_o0, out_to, out_p, buf, i, c - c0,
                              c - c0 + 1, acc, gt)
        for c in range(w):
            out[c0 + c] = buf[start, c]


#: Bytes of one block of candidate columns (:func:`_pair_blocks`): about what stays in the CPU's
#: cache while a block is swept (measured: 32 columns of 10,000 rows, 2.5 MB, 2.4-5x faster per
#: column-row than stored columns at load 23-25).
BLOCK_BYTES = 3 << 20


class _Pairs:
    """What both pair scorers keep: the current plan (its flat mode per node), the candidate pairs
    in slots ``0..R-1`` (``colof[s, j]``: the slot of pair ``(s, j)``, ``-1`` when not a candidate),
    the reach of every mode from the start, and the plan's E and P (a step recomputes them at the
    rows it can change, with the operations of a full evaluation)."""

    def __init__(self, mc: ModesCompiled, cur: np.ndarray):
        b = mc.base
        n, k, nm = b.n_nodes, mc.k, len(mc.modes)
        self.mc, self.cur = mc, cur.copy()
        self.man = mc.node_modes(self.cur).astype(np.int64)
        self.args = b.arrays._replace(mode_auto=self.man, mode_man=self.man, switch=np.full(n, -1, np.int64))
        self.none = np.zeros(0, np.int8)
        self.lo = np.where(mc.table[:, 0] >= 0, mc.table.min(axis=1), -1).astype(np.int64)
        self.hi = np.where(mc.table[:, 0] >= 0, mc.table.max(axis=1), -1).astype(np.int64)
        self.reach = np.zeros(n, np.int8)
        _union_reach(self.lo, self.hi, b.mode_g0, b.group_o0, b.out_to, b.start, self.reach)
        self.mark = np.zeros(n, np.int8)
        self.colof = np.full((k, nm), -1, np.int64)
        pairs = [(s, j) for s in range(k) for j in range(nm)
                 if mc.offers[s, j] and mc.degree[j] > mc.degree[self.cur[s]]]
        self.R = len(pairs)
        self.slot_s = np.empty(self.R, np.int64)
        self.slot_j = np.empty(self.R, np.int64)
        for c, (s, j) in enumerate(pairs):
            self.colof[s, j] = c
            self.slot_s[c], self.slot_j[c] = s, j
        self.E = np.empty(n)
        self.P = np.empty(n)
        K.evaluate_success(self.args, self.none, self.E, self.P)

    def _ordered(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(subtasks, modes, values)`` of the slots ``0..R-1`` in (subtask, mode) order."""
        R = self.R
        order = np.argsort(self.slot_s[:R] * self.colof.shape[1] + self.slot_j[:R], kind="stable")
        return self.slot_s[order], self.slot_j[order], values[:R][order]

    def _move(self, s: int, j: int) -> np.ndarray:
        """Subtask ``s`` to declared mode ``j``: the plan, the candidates (the pairs of ``s`` at or
        below ``d(j)`` leave, through :meth:`_drop`) and E and P updated; the rows the move can
        change (ascending)."""
        mc, b = self.mc, self.mc.base
        old = int(self.cur[s])
        self.cur[s] = j
        at = np.flatnonzero(mc.node_sub == s)
        new_modes = mc.table[at, j]
        changed = np.zeros(b.n_nodes, np.int8)
        changed[at[new_modes != mc.table[at, old]]] = 1
        self.man[at] = new_modes
        rows = _changed_rows(self.lo, self.hi, b.mode_g0, b.group_o0, b.out_to, self.reach, changed, self.mark)
        for jj in range(len(mc.modes)):
            c = int(self.colof[s, jj])
            if c >= 0 and mc.degree[jj] <= mc.degree[j]:
                last = self.R - 1
                if c != last:
                    self._drop(c, last)
                    ls, lj = int(self.slot_s[last]), int(self.slot_j[last])
                    self.slot_s[c], self.slot_j[c] = ls, lj
                    self.colof[ls, lj] = c
                self.colof[s, jj] = -1
                self.R = last
        K.evaluate_success_nodes(self.args, self.none, rows, self.E, self.P)
        return rows

    def _drop(self, c: int, last: int) -> None:
        """The pair in slot ``last`` moves to the leaving slot ``c``."""

    def level(self) -> tuple[float, float]:
        """``(E(start), P(reach a goal))`` of the current plan."""
        st = self.mc.base.start
        return float(self.E[st]), float(self.P[st])


class PairBlocks(_Pairs):
    """The generalised ladder's candidates on a graph without loops, scored afresh at every level
    in cache-sized blocks of columns (:func:`_pair_blocks`), for graphs where a step changes most
    rows (so stored columns, :class:`PairColumns`, would save little and stream every column through
    memory)."""

    def __init__(self, mc: ModesCompiled, cur: np.ndarray):
        super().__init__(mc, cur)
        n = mc.base.n_nodes
        self.all_rows = np.flatnonzero(self.reach).astype(np.int64)
        block = int(max(4, min(max(self.R, 1), BLOCK_BYTES // max(8 * n, 1))))
        self.buf = np.empty((n, block))
        self.acc, self.gt = np.empty(block), np.empty(block)
        self.out = np.empty(max(self.R, 1))

    def scores(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(subtasks, modes, E(start))`` of every candidate pair, in (subtask, mode) order."""
        _pair_blocks(self.args, self.mc.node_sub, self.mc.table, self.colof, self.R, self.all_rows, self.mc.base.start,
                     self.buf, self.acc, self.gt, self.out)
        return self._ordered(self.out)

    def commit(self, s: int, j: int) -> None:
        """Move subtask ``s`` to declared mode ``j`` (a candidate pair)."""
        self._move(s, j)


class PairColumns(_Pairs):
    """The generalised ladder's candidates on a graph without loops, every one's values kept at once.

    Column ``c`` of ``ST`` (N x pairs) holds the values of the current plan with the pair of slot
    ``c`` applied. Built once over every row; :meth:`commit` applies the winner: the pairs of its
    subtask at or below its new degree leave (the others keep their columns: applying them gives the
    same plan as before), and the remaining columns are recomputed only at the rows the move can
    change (the nodes of the subtask whose flat mode changes, and their ancestors through any mode).
    Every value is computed with the operations of a full evaluation of its plan (:func:`_pair_rows`),
    so each score has the bits of re-evaluating that plan.
    """

    def __init__(self, mc: ModesCompiled, cur: np.ndarray):
        super().__init__(mc, cur)
        n = mc.base.n_nodes
        self.ST = np.empty((n, max(self.R, 1)))
        self.acc, self.gt = np.empty(max(self.R, 1)), np.empty(max(self.R, 1))
        self.keep = np.zeros(0, np.int64)
        if self.R:
            self._rows(np.arange(n, dtype=np.int64))

    @staticmethod
    def fits(mc: ModesCompiled) -> bool:
        """Whether the columns (nodes x pairs doubles) stay within the dense scorer's memory bound."""
        from vaplan.engine._scorer import DENSE_MAX_BYTES

        pairs = int(mc.offers.sum())  # at least the pairs of the first level
        return mc.base.n_nodes * pairs * 8 <= DENSE_MAX_BYTES

    def _rows(self, rows: np.ndarray) -> None:
        _pair_rows(self.args, self.mc.node_sub, self.mc.table, self.colof, self.R, rows, self.ST, self.acc, self.gt)

    def scores(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(subtasks, modes, E(start))`` of every candidate pair, in (subtask, mode) order."""
        return self._ordered(self.ST[self.mc.base.start])

    def commit(self, s: int, j: int) -> None:
        """Move subtask ``s`` to declared mode ``j`` (a candidate pair)."""
        rows = self._move(s, j)
        if self.R:
            self._rows(rows)

    def _drop(self, c: int, last: int) -> None:
        # the moved column keeps its values at the rows the move cannot change (the others are
        # recomputed by commit; rows no mode reaches are never read)
        keep = np.flatnonzero((self.mark == 0) & (self.reach == 1))
        self.ST[keep, c] = self.ST[keep, last]
