"""Modes plans on the engine: a task with any number of modes, laid out once as flat arrays.

:class:`ModesCompiled` holds every mode of every node in the layout of
:class:`~vaplan.engine.CompiledTask` (nodes in evaluation order, each node's modes in its own
order) and, per node and declared mode, the flat mode the node runs when its subtask's plan mode is
that mode (:func:`vaplan.model.resolve`, the nearest degree). A modes plan is then a choice of one
flat mode per node: :meth:`ModesCompiled.compiled` makes the two-mode compiled task whose manual
modes are one plan and whose autonomous modes are another, which the engine's evaluators and ladder
scorer take as they are (its all-manual plan is the first, switching subtask ``s`` gives the
second's mode at ``s``'s nodes).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from vaplan.engine._compiled import CompiledTask, _FlatModes
from vaplan.model import Task, choices, lowest_mode, resolve

__all__ = ["ModesCompiled", "compile_modes"]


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
