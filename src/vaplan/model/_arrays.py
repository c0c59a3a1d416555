"""A task as flat arrays in declaration order: the form the fast readers build and the engine compiles.

:class:`TaskArrays` holds nodes, modes, groups and outcomes as NumPy arrays (the fast JSON reader
:mod:`vaplan.model._fast` and the binary reader :mod:`vaplan.model._npz` fill it);
:func:`check_values` applies the validator's numeric rules to them (the same rules, the same
messages), and :func:`build_task` derives the structure (the evaluation order = the validator's DFS
post-order, the loop flag, reachability) and returns a :class:`~vaplan.model.Task` whose nodes are
a :class:`LazyNodes` mapping: each :class:`~vaplan.model.Node` is built only when asked, so a
million-node graph loads without building ten million small objects. The arrays travel in the
task's cache (``"fast_arrays"``, a :class:`FastArrays`), which :func:`vaplan.engine.compile_task`
compiles without building the nodes. The model imports nothing of the engine.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from vaplan.model._task import (
    AUTONOMOUS,
    EMPTY,
    FIXED,
    MANUAL,
    PROB_TOL,
    Group,
    Mode,
    Node,
    Outcome,
    Task,
)

__all__ = ["TaskArrays", "FastArrays", "EvalIndex", "LazyNodes", "arrays_of", "check_values", "build_task",
           "GOAL", "FIXED_STEP", "ASSIGNABLE"]

#: node kinds in :attr:`TaskArrays.kind`
GOAL, FIXED_STEP, ASSIGNABLE = 0, 1, 2

class TaskArrays:
    """A task in declaration order: nodes (``ids``, ``kind``, subtask ``node_sub`` or -1, modes
    ``node_m0:node_m0[d+1]``, ``node_auto`` / ``node_man`` or -1), modes (``mode_cost``,
    ``grouped``, groups ``mode_g0``), groups (``group_fc``, ``failure_to`` node ``group_to`` or -1,
    failure probability ``group_fail``, outcomes ``group_o0``), outcomes (``out_to``, ``out_p``,
    ``out_cost``), and ``notes``: the annotations, sparse (``("node", d)``, ``("mode", m)``,
    ``("group", g)``, ``("outcome", o)`` -> a dict; absent: none); ``index`` (id -> evaluation
    position), ``order`` (evaluation position -> declaration index) and ``reach`` (reachable from
    start) once known. Pickles as the declaration-order fields (what :func:`build_task` needs)."""

    FIELDS = ("ids", "kind", "sub_ids", "node_sub", "node_auto", "node_man", "node_m0", "mode_cost", "grouped",
              "mode_g0", "group_fc", "group_to", "group_o0", "out_to", "out_p", "out_cost", "notes")
    __slots__ = (*FIELDS, "group_fail", "index", "order", "reach")

    ids: list[str]
    kind: np.ndarray
    sub_ids: list[str]
    node_sub: np.ndarray
    node_auto: np.ndarray
    node_man: np.ndarray
    node_m0: np.ndarray
    mode_cost: np.ndarray
    grouped: np.ndarray
    mode_g0: np.ndarray
    group_fc: np.ndarray
    group_to: np.ndarray
    group_o0: np.ndarray
    out_to: np.ndarray
    out_p: np.ndarray
    out_cost: np.ndarray
    notes: dict
    group_fail: np.ndarray
    index: EvalIndex
    order: np.ndarray
    reach: np.ndarray

    def __init__(self, **values):
        self.notes: dict = {}
        for name, v in values.items():
            setattr(self, name, v)

    def __getstate__(self):
        return {name: getattr(self, name) for name in self.FIELDS}

    def __setstate__(self, state) -> None:
        for name, v in state.items():
            setattr(self, name, v)

    def note(self, kind: str, i: int) -> Mapping[str, Any]:
        """The annotations of object ``i`` of ``kind`` (node, mode, group, outcome), read-only."""
        notes = self.notes.get((kind, i)) if self.notes else None
        return MappingProxyType(notes) if notes else EMPTY


def arrays_of(task: Task) -> TaskArrays:
    """The arrays of ``task`` in declaration order, annotations included (the fast readers' own,
    or built from the nodes once)."""
    fast = task._cache.get("fast_arrays")
    if fast is not None:
        return fast.arrays
    built = task._cache.get("arrays")
    if built is None:
        built = task._cache["arrays"] = _build_arrays(task)
    return built


def reduce_task(task: Task) -> tuple:
    """``Task.__reduce__``: a task pickles as its arrays (numpy buffers, no per-node objects) and
    unpickles as an equal task whose nodes are built when asked."""
    a = arrays_of(task)
    start = a.ids.index(task.start)
    return task_from_arrays, (a, task.name, start, task.units, dict(task.subtasks), dict(task.annotations),
                              task.source)


def task_from_arrays(a: TaskArrays, name: str, start: int, units: str | None, subtasks: dict,
                     annotations: dict, source: str | None) -> Task:
    """The task of arrays that were a task's (unpickling: nothing to report, the values checked
    when that task was made)."""
    if check_values(a, math.inf) is not None:
        raise ValueError("the pickled task's numbers are not valid")
    return build_task(a, name=name, start=start, units=units, subtasks=subtasks, source=source,
                      annotations=annotations)[0]


def _build_arrays(task: Task) -> TaskArrays:
    ids = list(task.nodes)
    pos = {nid: d for d, nid in enumerate(ids)}
    sub_pos = {s: j for j, s in enumerate(task.subtasks)}
    kind: list[int] = []
    node_sub: list[int] = []
    node_auto: list[int] = []
    node_man: list[int] = []
    node_m0 = [0]
    mode_cost: list[float] = []
    grouped: list[bool] = []
    mode_g0 = [0]
    group_fc: list[float] = []
    group_to: list[int] = []
    group_o0 = [0]
    out_to: list[int] = []
    out_p: list[float] = []
    out_cost: list[float] = []
    notes: dict = {}

    def keep(kind_: str, i: int, ann) -> None:
        if ann:
            notes[(kind_, i)] = dict(ann)

    for d, node in enumerate(task.nodes.values()):
        kind.append({"goal": GOAL, "fixed": FIXED_STEP}.get(node.kind, ASSIGNABLE))
        node_sub.append(sub_pos[node.subtask] if node.subtask is not None and node.kind == "assignable" else -1)
        keep("node", d, node.annotations)
        slots = {AUTONOMOUS: -1, MANUAL: -1}
        for name, m in node.modes.items():
            if name in slots:
                slots[name] = len(mode_cost)
            keep("mode", len(mode_cost), m.annotations)
            mode_cost.append(m.cost)
            grouped.append(m.grouped)
            for g in m.groups:
                keep("group", len(group_fc), g.annotations)
                group_fc.append(g.failure_cost)
                group_to.append(-1 if g.failure_to is None else pos[g.failure_to])
                for o in g.outcomes:
                    keep("outcome", len(out_to), o.annotations)
                    out_to.append(pos[o.to])
                    out_p.append(o.p)
                    out_cost.append(o.cost)
                group_o0.append(len(out_to))
            mode_g0.append(len(group_fc))
        node_auto.append(slots[AUTONOMOUS])
        node_man.append(slots[MANUAL])
        node_m0.append(len(mode_cost))
    i8 = np.int64
    return TaskArrays(ids=ids, kind=np.asarray(kind, i8), sub_ids=list(task.subtasks),
                      node_sub=np.asarray(node_sub, i8), node_auto=np.asarray(node_auto, i8),
                      node_man=np.asarray(node_man, i8), node_m0=np.asarray(node_m0, i8),
                      mode_cost=np.asarray(mode_cost, np.float64), grouped=np.asarray(grouped, np.bool_),
                      mode_g0=np.asarray(mode_g0, i8), group_fc=np.asarray(group_fc, np.float64),
                      group_to=np.asarray(group_to, i8), group_o0=np.asarray(group_o0, i8),
                      out_to=np.asarray(out_to, i8), out_p=np.asarray(out_p, np.float64),
                      out_cost=np.asarray(out_cost, np.float64), notes=notes)


def _switchable(a: TaskArrays) -> tuple[str, ...]:
    both = (a.node_auto >= 0) & (a.node_man >= 0)
    used = np.zeros(len(a.sub_ids), np.bool_)
    used[a.node_sub[both]] = True
    return tuple(a.sub_ids[j] for j in np.flatnonzero(used))


def check_values(a: TaskArrays, prob_tol: float) -> tuple[str, str] | None:
    """The first number the validator refuses, as ``(key path, message)`` (``None`` when all are
    valid: costs finite and >= 0, each p in (0, 1], each group's p summed left to right at most
    ``1 + prob_tol``); sets :attr:`TaskArrays.group_fail` (each group's failure probability)."""
    for name, values in (("cost", a.mode_cost), ("failure_cost", a.group_fc), ("outcome cost", a.out_cost)):
        bad = ~np.isfinite(values) | (values < 0)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            v = float(values[i])
            place = {"cost": _mode_place(a, i) + ".cost", "failure_cost": _group_place(a, i) + ".failure_cost",
                     "outcome cost": _outcome_place(a, i) + ".cost"}[name]
            return place, (f"must be a finite number, got {v:g}" if not np.isfinite(v) else f"must be >= 0, got {v:g}")
    bad = ~np.isfinite(a.out_p) | (a.out_p <= 0) | (a.out_p > 1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        v = float(a.out_p[i])
        return _outcome_place(a, i) + ".p", (f"must be a finite number, got {v:g}" if not np.isfinite(v)
                                              else f"must be in (0, 1], got {v:g}")
    from vaplan.model import _fastkernels as K

    psum = K.group_sums(a.group_o0, a.out_p)
    bad = psum > 1 + prob_tol
    if bad.any():
        g = int(np.flatnonzero(bad)[0])
        return _group_place(a, g) + ".next", f"probabilities sum to {float(psum[g]):.12g}, over 1"
    miss = 1.0 - psum
    a.group_fail = np.where(miss > PROB_TOL, miss, 0.0)
    return None


def _mode_place(a: TaskArrays, m: int) -> str:
    d = int(np.searchsorted(a.node_m0, m, side="right")) - 1
    name = FIXED if a.kind[d] == FIXED_STEP else (AUTONOMOUS if a.node_auto[d] == m else MANUAL)
    return f"nodes.{a.ids[d]}.{name}"


def _group_place(a: TaskArrays, g: int) -> str:
    m = int(np.searchsorted(a.mode_g0, g, side="right")) - 1
    place = _mode_place(a, m)
    return f"{place}.groups[{g - int(a.mode_g0[m])}]" if a.grouped[m] else place


def _outcome_place(a: TaskArrays, o: int) -> str:
    g = int(np.searchsorted(a.group_o0, o, side="right")) - 1
    return f"{_group_place(a, g)}.next[{o - int(a.group_o0[g])}]"


def build_task(a: TaskArrays, *, name: str, start: int, units: str | None, subtasks: Mapping[str, str],
               source: str | None, annotations: Mapping[str, Any] | None = None) -> tuple[Task, list[str]]:
    """The task of the checked arrays ``a`` (:func:`check_values` passed) and its lint warnings;
    ``start`` is the start node's declaration index, ``annotations`` the task's own."""
    from vaplan.model import _fastkernels as K

    n = len(a.ids)
    succ_0, succ = K.successors(a.kind, a.node_m0, a.node_auto, a.node_man, a.mode_g0, a.group_o0, a.out_to,
                                a.group_to)
    order = np.empty(n, np.int64)
    cyclic = bool(K.dfs_order(succ_0, succ, order))
    sw = _switchable(a)
    a.order = order
    fast = FastArrays(a, order, start, sw, cyclic)
    a.index = EvalIndex(fast)
    task = Task(name=name, start=a.ids[start], subtasks=MappingProxyType(dict(subtasks)), nodes=LazyNodes(a),
                units=units, source=source, annotations=MappingProxyType(dict(annotations or {})))
    task._cache["switchable"] = sw
    task._cache["fast_arrays"] = fast
    task._cache["cyclic"] = cyclic
    # Task.continues_after_failure from the arrays (its walk over the lazy nodes would build every Node object)
    task._cache["continues_after_failure"] = bool((a.group_to >= 0).any())
    # Task.total_cost from the arrays (iterating the lazy nodes would build every Node object)
    with np.errstate(over="ignore"):  # an infinite total is refused by the caller, with its message
        task._cache["total_cost"] = float(a.mode_cost.sum() + a.group_fc.sum() + a.out_cost.sum())
    a.reach = K.reachable_from(start, succ_0, succ)
    return task, _notes(a, a.reach)


def _notes(a: TaskArrays, reach: np.ndarray) -> list[str]:
    """The warnings of :func:`vaplan.model.lint`, from the arrays."""
    notes = []
    if not reach.all():
        notes.append(f"nodes: unreachable from start: {', '.join(a.ids[i] for i in np.flatnonzero(~reach))}")
    used = np.bincount(a.node_sub[a.node_sub >= 0], minlength=len(a.sub_ids))
    if (used == 0).any():
        notes.append(f"subtasks: declared but not used by any node: "
                     f"{', '.join(a.sub_ids[j] for j in np.flatnonzero(used == 0))}")
    return notes


class FastArrays:
    """What the fast reader hands to :func:`vaplan.engine.compile_task`: the parsed ``arrays`` in
    declaration order (:class:`TaskArrays`), the evaluation ``order`` (declaration index per evaluation
    position), the ``start`` declaration index, the switchable subtasks, the node ids in evaluation
    order, and whether the graph has a loop."""

    __slots__ = ("arrays", "order", "start", "switchable", "cyclic", "_eval_ids")

    def __init__(self, arrays, order, start, switchable, cyclic):
        self.arrays, self.order, self.start = arrays, order, start
        self.switchable, self.cyclic = switchable, cyclic
        self._eval_ids: tuple[str, ...] | None = None

    @property
    def eval_ids(self) -> tuple[str, ...]:
        """The node ids in evaluation order (built on first use)."""
        if self._eval_ids is None:
            by_decl = np.empty(len(self.order), object)
            by_decl[:] = self.arrays.ids
            self._eval_ids = tuple(by_decl[self.order].tolist())
        return self._eval_ids


class EvalIndex(Mapping):
    """Node id -> evaluation position, the dict built on first use (a million-node task that is
    only evaluated never needs it)."""

    __slots__ = ("_fast", "_index")

    def __init__(self, fast: FastArrays):
        self._fast = fast
        self._index: dict[str, int] | None = None

    @property
    def ids(self) -> tuple[str, ...]:
        """The node ids in evaluation order."""
        return self._fast.eval_ids

    def _dict(self) -> dict[str, int]:
        if self._index is None:
            ids = self._fast.eval_ids
            self._index = dict(zip(ids, range(len(ids)), strict=True))
        return self._index

    def __getitem__(self, key: str) -> int:
        return self._dict()[key]

    def __contains__(self, key: object) -> bool:
        return key in self._dict()

    def __iter__(self) -> Iterator[str]:
        return iter(self._fast.eval_ids)

    def __len__(self) -> int:
        return len(self._fast.order)


class LazyNodes(Mapping):
    """A read-only mapping node id -> :class:`~vaplan.model.Node` over the parsed arrays, building
    (and keeping) each node on first access; iteration order is declaration order."""

    __slots__ = ("_a", "_built")

    def __init__(self, arrays: TaskArrays):
        self._a = arrays
        self._built: dict[str, Node] = {}

    def __len__(self) -> int:
        return len(self._a.ids)

    def __iter__(self) -> Iterator[str]:
        return iter(self._a.ids)

    def __contains__(self, key: object) -> bool:
        return key in self._a.index

    def __getitem__(self, key: str) -> Node:
        try:
            return self._built[key]
        except KeyError:
            pass
        d = int(self._a.order[self._a.index[key]])  # KeyError for an unknown id, as a dict would
        node = self._built[key] = self._node(d)
        return node

    def __repr__(self) -> str:
        return f"<LazyNodes: {len(self)} nodes, {len(self._built)} built>"

    def _node(self, d: int) -> Node:
        a = self._a
        nid = a.ids[d]
        m0 = int(a.node_m0[d])
        notes = a.note("node", d)
        if a.kind[d] == 0:
            return Node(nid, "goal", annotations=notes)
        if a.kind[d] == 1:
            return Node(nid, "fixed", modes=MappingProxyType({FIXED: self._mode(m0)}), annotations=notes)
        modes: dict[str, Mode] = {}
        if a.node_auto[d] >= 0:
            modes[AUTONOMOUS] = self._mode(int(a.node_auto[d]))
        if a.node_man[d] >= 0:
            modes[MANUAL] = self._mode(int(a.node_man[d]))
        return Node(nid, "assignable", subtask=a.sub_ids[a.node_sub[d]], modes=MappingProxyType(modes),
                    annotations=notes)

    def _mode(self, m: int) -> Mode:
        a = self._a
        ids = a.ids
        note = a.note
        groups = []
        g0, g1 = int(a.mode_g0[m]), int(a.mode_g0[m + 1])
        o_first, o_last = int(a.group_o0[g0]), int(a.group_o0[g1])
        to_l = a.out_to[o_first:o_last].tolist()
        p_l = a.out_p[o_first:o_last].tolist()
        c_l = a.out_cost[o_first:o_last].tolist()
        bounds = a.group_o0[g0:g1 + 1].tolist()
        for k, g in enumerate(range(g0, g1)):
            o0, o1 = bounds[k], bounds[k + 1]
            outs = tuple(Outcome(ids[to_l[o - o_first]], p_l[o - o_first], c_l[o - o_first], note("outcome", o))
                         for o in range(o0, o1))
            to = int(a.group_to[g])
            groups.append(Group(outs, float(a.group_fc[g]), None if to < 0 else ids[to], note("group", g)))
        return Mode(float(a.mode_cost[m]), tuple(groups), grouped=bool(a.grouped[m]), annotations=note("mode", m))

    def _derived(self, key: str) -> Any:
        """Derived structure of :class:`~vaplan.model.Task` computed from the arrays (or ``None``)."""
        a = self._a
        if key == "topo":
            return a.index.ids[::-1]
        if key == "lint":
            return _notes(a, a.reach)
        if key == "goals":
            return tuple(a.ids[d] for d in np.flatnonzero(a.kind == GOAL).tolist())
        if key == "n_outcomes":
            return len(a.out_to)
        if key == "repeated":
            both = (a.node_auto >= 0) & (a.node_man >= 0)
            many = np.bincount(a.node_sub[both], minlength=len(a.sub_ids)) > 1
            return tuple(a.sub_ids[j] for j in np.flatnonzero(many).tolist())
        if key == "reachable":
            return frozenset(a.ids[d] for d in np.flatnonzero(a.reach).tolist())
        if key == "nodes_of":
            out: dict[str, list[str]] = {s: [] for s in a.sub_ids}
            ids, sub_ids = a.ids, a.sub_ids
            for d in np.flatnonzero(a.node_sub >= 0).tolist():
                out[sub_ids[a.node_sub[d]]].append(ids[d])
            return MappingProxyType({k: tuple(v) for k, v in out.items()})
        if key == "fixed_subtasks":
            both = (a.node_auto >= 0) & (a.node_man >= 0)
            k = len(a.sub_ids)
            sw = np.bincount(a.node_sub[both], minlength=k) > 0
            lab = a.node_sub >= 0
            auto = np.bincount(a.node_sub[lab & (a.node_auto >= 0)], minlength=k) > 0
            man = np.bincount(a.node_sub[lab & (a.node_man >= 0)], minlength=k) > 0
            fixed: dict[str, str] = {}
            for j in np.flatnonzero((auto | man) & ~sw).tolist():
                fixed[a.sub_ids[j]] = "mixed" if auto[j] and man[j] else (AUTONOMOUS if auto[j] else MANUAL)
            return MappingProxyType(fixed)
        return None

