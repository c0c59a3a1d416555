"""The task graph as flat arrays, in reverse topological order, for the compiled kernels.

Layout (all int64 / float64 NumPy arrays):

- nodes ``0..N-1`` are numbered so that every node comes *after* its successors (evaluation order);
- ``mode_auto[i]``, ``mode_man[i]``: the mode a plan uses at node ``i`` when its switch is
  autonomous / manual (both the same for fixed steps and single-mode nodes, ``-1`` at goals);
- ``switch[i]``: index into :attr:`CompiledTask.switchable` of the node's subtask when the node offers
  both modes, else ``-1``;
- modes: ``mode_cost``, groups ``mode_g0[m]:mode_g0[m+1]``;
- groups: ``group_const[g] = sum p_o c_o + max(0, 1 - sum p_o) * failure_cost`` (Eq. 3.13-3.15 with the
  outcome costs folded in), outcomes ``group_o0[g]:group_o0[g+1]``;
- outcomes: ``out_to`` (node index), ``out_p``; a group with ``failure_to`` has one more outcome at
  the end of its range, its failure transition (``p`` = the failure mass, ``fail_out[g]`` its index;
  ``-1`` for groups whose failure ends the task);
- ``cyclic``: whether the graph has a loop (:attr:`vaplan.model.Task.cyclic`: some outcome goes to a
  node at or after its own index); the sweeps of :mod:`vaplan.engine._kernels` then do not apply
  (the loop solver of :mod:`vaplan.engine._ssp` does).

The kernels take the nine arrays as one :class:`KernelArrays` (:attr:`CompiledTask.arrays`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any, NamedTuple, cast

import numpy as np

from vaplan.model import AUTONOMOUS, MANUAL, Task
from vaplan.model._task import missing_mass

if TYPE_CHECKING:
    from vaplan.engine._ssp import LoopStructure

__all__ = ["CompiledTask", "KernelArrays", "compile_task"]


class KernelArrays(NamedTuple):
    """The nine arrays of a :class:`CompiledTask` the Numba kernels take, as one argument.

    Nodes are in evaluation order (successors first); see the module docstring for the layout.

    Attributes
    ----------
    mode_auto, mode_man : numpy.ndarray
        int64 per node: the mode a plan uses when the node's switch is autonomous / manual (the same
        for fixed steps and single-mode nodes, ``-1`` at goals).
    switch : numpy.ndarray
        int64 per node: the index of its subtask among the switchable ones, ``-1`` when the node
        does not offer both modes.
    mode_cost : numpy.ndarray
        float64 per mode: its cost ``mu``.
    mode_g0 : numpy.ndarray
        int64, one more than the modes: mode ``m``'s groups are ``mode_g0[m]:mode_g0[m+1]``.
    group_const : numpy.ndarray
        float64 per group: ``sum p_o c_o + max(0, 1 - sum p_o) * failure_cost`` (Eq. 3.13-3.15).
    group_o0 : numpy.ndarray
        int64, one more than the groups: group ``g``'s outcomes are ``group_o0[g]:group_o0[g+1]``.
    out_to : numpy.ndarray
        int64 per outcome: the node it leads to.
    out_p : numpy.ndarray
        float64 per outcome: its probability.
    """

    mode_auto: np.ndarray
    mode_man: np.ndarray
    switch: np.ndarray
    mode_cost: np.ndarray
    mode_g0: np.ndarray
    group_const: np.ndarray
    group_o0: np.ndarray
    out_to: np.ndarray
    out_p: np.ndarray


@dataclass(frozen=True, eq=False)
class CompiledTask:
    ids: tuple[str, ...]  # node id per index (evaluation order)
    index: dict[str, int]
    start: int
    switchable: tuple[str, ...]
    mode_auto: np.ndarray
    mode_man: np.ndarray
    switch: np.ndarray
    mode_cost: np.ndarray
    mode_g0: np.ndarray
    group_const: np.ndarray
    group_o0: np.ndarray
    out_to: np.ndarray
    out_p: np.ndarray
    fail_out: np.ndarray = None  # type: ignore[assignment]
    cyclic: bool = False

    @property
    def n_nodes(self) -> int:
        return len(self.ids)

    @cached_property
    def loops(self) -> LoopStructure:
        """The graph's strongly connected components as the loop solver's units
        (:func:`vaplan.engine._ssp.loop_structure`), computed on first use."""
        from vaplan.engine._ssp import loop_structure

        return loop_structure(self)

    @cached_property
    def single_group(self) -> bool:
        """Whether every mode has one outcome group (Model III)."""
        return bool((np.diff(self.mode_g0) == 1).all())

    @cached_property
    def predecessors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(ptr, outcomes, out_group)``: per node the outcomes leading to it (CSR), and each
        outcome's group (what the loop solver's proper set walks back along)."""
        from vaplan.engine._ssp import out_predecessors

        ptr, pred = out_predecessors(self.n_nodes, self.out_to)
        return ptr, pred, np.repeat(np.arange(len(self.group_const), dtype=np.int64), np.diff(self.group_o0))

    @cached_property
    def arrays(self) -> KernelArrays:
        """The arrays the kernels take, the fields of the same names (the same array objects, so
        in-place updates show; a ``dataclasses.replace`` copy gives its own)."""
        return KernelArrays(*(getattr(self, name) for name in KernelArrays._fields))

    def repriced(self, *, mode_cost: np.ndarray | None = None, group_const: np.ndarray | None = None,
                 out_p: np.ndarray | None = None) -> CompiledTask:
        """The same graph with other numbers (e.g. one posterior sample): a copy with the given arrays
        in place of its own, sharing the structure derived from the graph alone (:attr:`loops`,
        :attr:`predecessors`, :attr:`single_group`)."""
        given: dict[str, Any] = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in
                                 (("mode_cost", mode_cost), ("group_const", group_const), ("out_p", out_p))
                                 if v is not None}
        new = replace(self, **given)
        for key in ("loops", "predecessors", "single_group"):
            if key in self.__dict__:
                new.__dict__[key] = self.__dict__[key]
        return new

    def plan_vector(self, autonomous) -> np.ndarray:
        """A 0/1 vector over :attr:`switchable` (1 = autonomous) from subtask ids."""
        pos = {s: i for i, s in enumerate(self.switchable)}
        v = np.zeros(len(self.switchable), dtype=np.int8)
        for s in autonomous:
            i = pos.get(s)
            if i is not None:
                v[i] = 1
        return v


def compile_task(task: Task) -> CompiledTask:
    """Flatten ``task`` into the arrays the engine's kernels evaluate (Eq. 3.8).

    The result is kept with the task (:meth:`vaplan.model.Task.cached`): the model is immutable.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    CompiledTask
        Nodes in evaluation order with their modes, groups and outcomes as flat arrays.

    Examples
    --------
    >>> from vaplan.engine import compile_task
    >>> from vaplan.testing import toy_task
    >>> task = toy_task()
    >>> compile_task(task) is compile_task(task)
    True
    >>> compile_task(task).n_nodes == len(task.nodes)
    True
    """
    return task.cached("compiled", lambda: _compile(task))


def _compile(task: Task) -> CompiledTask:
    if task.multimode:  # --autonomous on a task with modes of its own: its two-mode view
        return compile_task(task.two_mode)
    fast = task.cached("fast_arrays")
    if fast is not None:
        return _compile_fast(fast, cyclic=task.cyclic)
    order = task.topological_order[::-1]
    index = {nid: i for i, nid in enumerate(order)}
    flat = _FlatModes(index)
    mode_auto, mode_man, switch = _lay_out_nodes(task, order, flat)
    return CompiledTask(
        ids=tuple(order),
        index=index,
        start=index[task.start],
        switchable=task.switchable,
        mode_auto=mode_auto,
        mode_man=mode_man,
        switch=switch,
        **flat.arrays(),
        cyclic=task.cyclic,
    )


def _lay_out_nodes(task: Task, order, flat: _FlatModes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``mode_auto``, ``mode_man`` and ``switch`` per node in evaluation ``order``, each mode appended
    to ``flat`` as it is met."""
    sw_pos = {s: i for i, s in enumerate(task.switchable)}
    n = len(order)
    mode_auto = np.full(n, -1, np.int64)
    mode_man = np.full(n, -1, np.int64)
    switch = np.full(n, -1, np.int64)
    for i, nid in enumerate(order):
        node = task.nodes[nid]
        if node.kind == "goal":
            continue
        if node.switchable:
            mode_auto[i] = flat.add(node.modes[AUTONOMOUS])
            mode_man[i] = flat.add(node.modes[MANUAL])
            switch[i] = sw_pos[cast(str, node.subtask)]  # a switchable node has a subtask
        else:
            mode_auto[i] = mode_man[i] = flat.add(next(iter(node.modes.values())))
    return mode_auto, mode_man, switch


class _FlatModes:
    """Modes, their groups and outcomes appended one mode at a time: the flat arrays of a
    :class:`CompiledTask` (a group's constant folds in its outcome and failure costs, Eq. 3.13-3.15; a
    group with ``failure_to`` gets its failure transition as a last outcome)."""

    def __init__(self, index: dict[str, int]):
        self.index = index
        self.mode_cost: list[float] = []
        self.mode_g0: list[int] = [0]
        self.group_const: list[float] = []
        self.group_o0: list[int] = [0]
        self.out_to: list[int] = []
        self.out_p: list[float] = []
        self.fail_out: list[int] = []

    def add(self, mode) -> int:
        """Append ``mode``; its index."""
        for g in mode.groups:
            self._add_group(g)
        self.mode_cost.append(mode.cost)
        self.mode_g0.append(len(self.group_const))
        return len(self.mode_cost) - 1

    def _add_group(self, g) -> None:
        psum = 0.0
        const = 0.0
        for o in g.outcomes:
            self.out_to.append(self.index[o.to])
            self.out_p.append(o.p)
            psum += o.p
            const += o.p * o.cost
        fail = missing_mass(psum)
        const += fail * g.failure_cost
        if g.failure_to is None:
            self.fail_out.append(-1)
        else:
            self.fail_out.append(len(self.out_to))
            self.out_to.append(self.index[g.failure_to])
            self.out_p.append(fail)
        self.group_const.append(const)
        self.group_o0.append(len(self.out_to))

    def arrays(self) -> dict[str, np.ndarray]:
        return {"mode_cost": np.asarray(self.mode_cost, np.float64), "mode_g0": np.asarray(self.mode_g0, np.int64),
                "group_const": np.asarray(self.group_const, np.float64),
                "group_o0": np.asarray(self.group_o0, np.int64), "out_to": np.asarray(self.out_to, np.int64),
                "out_p": np.asarray(self.out_p, np.float64), "fail_out": np.asarray(self.fail_out, np.int64)}


def _compile_fast(f, *, cyclic: bool) -> CompiledTask:
    """Compile the fast JSON reader's raw arrays (:class:`vaplan.model._fast.FastArrays`): the same
    arrays, in the same evaluation order and float arithmetic, as :func:`compile_task` builds."""
    from vaplan.engine._kernels import compile_arrays

    a, order, switchable = f.arrays, f.order, f.switchable
    n = order.shape[0]
    sw_pos = np.full(len(a.sub_ids), -1, np.int64)
    pos = {s: j for j, s in enumerate(a.sub_ids)}
    for k, s in enumerate(switchable):
        sw_pos[pos[s]] = k
    group_fc, group_o0, out_to, out_p, out_cost = _with_failure_outcomes(a)
    n_modes, n_groups, n_out = len(a.mode_cost), len(group_fc), len(out_p)
    mode_auto = np.empty(n, np.int64)
    mode_man = np.empty(n, np.int64)
    switch = np.empty(n, np.int64)
    mode_cost = np.empty(n_modes, np.float64)
    mode_g0 = np.empty(n_modes + 1, np.int64)
    group_const = np.empty(n_groups, np.float64)
    c_group_o0 = np.empty(n_groups + 1, np.int64)
    c_out_to = np.empty(n_out, np.int64)
    c_out_p = np.empty(n_out, np.float64)
    compile_arrays(order, a.node_m0, a.node_auto, a.node_man, a.node_sub, sw_pos, a.mode_cost, a.mode_g0,
                   group_fc, group_o0, out_to, out_p, out_cost, mode_auto, mode_man, switch,
                   mode_cost, mode_g0, group_const, c_group_o0, c_out_to, c_out_p)
    fail_out = np.full(n_groups, -1, np.int64)
    if (a.group_to >= 0).any():
        fails = a.group_to[_groups_in_order(a, order)] >= 0
        fail_out[fails] = c_group_o0[1:][fails] - 1
    return CompiledTask(ids=f.eval_ids, index=a.index, start=int(np.flatnonzero(order == f.start)[0]),
                        switchable=switchable, mode_auto=mode_auto, mode_man=mode_man, switch=switch,
                        mode_cost=mode_cost, mode_g0=mode_g0, group_const=group_const, group_o0=c_group_o0,
                        out_to=c_out_to, out_p=c_out_p, fail_out=fail_out, cyclic=cyclic)


def _with_failure_outcomes(a):
    """The raw groups and outcomes with each ``failure_to`` as one more outcome at the end of its
    group (p = the failure mass, cost = the failure cost, the group's own failure cost then 0): the
    layout and the sums of :func:`compile_task`."""
    has = a.group_to >= 0
    if not has.any():
        return a.group_fc, a.group_o0, a.out_to, a.out_p, a.out_cost
    shift = np.zeros(len(has) + 1, np.int64)
    np.cumsum(has, out=shift[1:])
    group_o0 = a.group_o0 + shift
    owner = np.repeat(np.arange(len(has)), np.diff(a.group_o0))
    moved = np.arange(len(a.out_to)) + shift[owner]
    extra = group_o0[1:][has] - 1
    out = []
    for old, new in ((a.out_to, a.group_to[has]), (a.out_p, a.group_fail[has]), (a.out_cost, a.group_fc[has])):
        x = np.empty(len(old) + len(new), old.dtype)
        x[moved] = old
        x[extra] = new
        out.append(x)
    return (np.where(has, 0.0, a.group_fc), group_o0, *out)


def _groups_in_order(a, order) -> np.ndarray:
    """The raw group of each compiled group: nodes in evaluation order, a switchable node's
    autonomous then manual mode (another node's one mode), each mode's groups."""
    both = (a.node_auto[order] >= 0) & (a.node_man[order] >= 0)
    live = a.node_m0[order + 1] > a.node_m0[order]
    first = np.where(both, a.node_auto[order], a.node_m0[order])
    second = np.where(both, a.node_man[order], -1)
    modes = np.stack([np.where(live, first, -1), np.where(live, second, -1)], axis=1).ravel()
    modes = modes[modes >= 0]
    g0 = a.mode_g0[modes]
    counts = a.mode_g0[modes + 1] - g0
    return np.repeat(g0, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
