"""Fast path of the JSON reader: a strict Numba reader into flat arrays, lazily built nodes.

:func:`fast_load_json` accepts exactly the plain ``vaplan/1`` JSON documents (no annotations, ids
written as ASCII strings without escapes, an assignable node's ``autonomous`` mode before its
``manual`` one) and returns ``None`` for anything else -- a syntax error, a duplicate key, a rule
broken, a feature it does not handle -- so that the caller falls back to the stdlib reader and
:func:`vaplan.model._validate.validate`, which produce the error messages. Whatever it accepts, it
accepts with the validator's rules (the module docstring and :data:`~vaplan.model._validate.SCHEMA`
there), so the task equals the slow path's.

The returned :class:`~vaplan.model.Task` holds a :class:`LazyNodes` mapping that builds a
:class:`~vaplan.model.Node` only when asked, and carries the parsed arrays (declaration order, with the
evaluation order = the validator's DFS post-order) in its cache under ``"fast_arrays"``;
:func:`vaplan.engine.compile_task` compiles them without building the nodes, so a million-node graph
loads without building ten million small objects. The model imports nothing of the engine.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from vaplan.errors import VaplanWarning
from vaplan.model._task import AUTONOMOUS, FIXED, MANUAL, Group, Mode, Node, Outcome, Task

__all__ = ["fast_load_json", "LazyNodes"]

_BOM = b"\xef\xbb\xbf"

#: Smallest JSON document (bytes) that :func:`vaplan.load_task` / :func:`vaplan.loads_task` hand to
#: the fast reader: below it the stdlib reader is quicker than loading the compiled reader (and the
#: first use of the compiled reader on a machine compiles it, ~20 s, cached afterwards).
MIN_BYTES = 1 << 20


class _Fallback(Exception):
    """The fast path does not take this document (the slow path decides)."""


def _nonneg(x: np.ndarray) -> bool:
    return bool(np.isfinite(x).all() and (x >= 0).all())


def fast_load_json(data: bytes, *, source: str, warn: bool = True, stacklevel: int = 3,
                   strip_bom: bool = True) -> Task | None:
    """The task in the JSON ``data``, or ``None`` when the slow path must decide (see module doc)."""
    if strip_bom and data[:3] == _BOM:
        data = data[3:]
    try:
        task, notes = _build(data, source)
    except _Fallback:
        return None
    if warn:
        for msg in notes:
            warnings.warn(f"{source}: {msg}", VaplanWarning, stacklevel=stacklevel)
    return task


def _parse(data: bytes):
    from vaplan.model import _fastkernels as K

    buf = np.frombuffer(data, dtype=np.uint8)
    n_obj = data.count(b"{") + 1
    n_col = data.count(b":") + 1
    # upper bounds; np.empty pages that are never written cost no memory
    top = np.empty(8, np.int64)
    sub_sp = np.empty((n_col, 4), np.int64)
    node_sp = np.empty((n_obj, 2), np.int64)
    node_i = np.empty((n_obj, 6), np.int64)
    mode_f = np.empty((n_obj, 2), np.float64)
    mode_i = np.empty((n_obj, 2), np.int64)
    grp_f = np.empty((n_obj, 1), np.float64)
    grp_i = np.empty(n_obj, np.int64)
    out_sp = np.empty((n_obj, 2), np.int64)
    out_f = np.empty((n_obj, 2), np.float64)
    for cap in (1 << 16, n_col):
        deferred = np.empty((cap, 4), np.int64)
        C = np.zeros(6, np.int64)
        status = K.parse_json_task(buf, top, sub_sp, node_sp, node_i, mode_f, mode_i, grp_f, grp_i, out_sp,
                                   out_f, deferred, C)
        if status != K.PARSE_MORE_ROOM:
            break
    if status != K.PARSE_OK:
        raise _Fallback
    ns, nn, nm, ng, no, nd = C.tolist()
    return (buf, top, sub_sp[:ns], node_sp[:nn], node_i[:nn], mode_f[:nm], mode_i[:nm], grp_f[:ng, 0],
            grp_i[:ng], out_sp[:no], out_f[:no], deferred[:nd])


def _build(data: bytes, source: str) -> tuple[Task, list[str]]:
    from vaplan.model import _fastkernels as K
    from vaplan.model._validate import FORMAT, PROB_TOL

    buf, top, sub_sp, node_sp, node_i, mode_f, mode_i, grp_f, grp_i, out_sp, out_f, deferred = _parse(data)
    try:
        text = data.decode("ascii")  # the reader took ASCII bytes only
    except UnicodeDecodeError:
        raise _Fallback from None
    top = top.tolist()
    if top[0] >= 0 and text[top[0]:top[1]] != FORMAT:
        raise _Fallback
    name = text[top[2]:top[3]]
    units = text[top[4]:top[5]] if top[4] >= 0 else None
    start_id = text[top[6]:top[7]]

    mode_cost = mode_f[:, 0].copy()
    mode_fc = mode_f[:, 1].copy()
    group_fc = grp_f.copy()
    out_p = out_f[:, 0].copy()
    out_cost = out_f[:, 1].copy()
    if len(deferred):
        targets = (mode_cost, mode_fc, group_fc, out_p, out_cost)
        for tgt, idx, s, e in deferred.tolist():
            targets[tgt][idx] = float(text[s:e])

    # -- ids --------------------------------------------------------------------------------------
    if (node_sp[:, 1] <= node_sp[:, 0]).any() or (sub_sp[:, 1] <= sub_sp[:, 0]).any():
        raise _Fallback  # an empty id
    n = len(node_sp)
    ids = list(map(text.__getitem__, map(slice, node_sp[:, 0].tolist(), node_sp[:, 1].tolist())))
    sub_ids = [text[s:e] for s, e in sub_sp[:, :2].tolist()]
    subtasks = {k: ("" if s < 0 else text[s:e]) for k, (s, e) in zip(sub_ids, sub_sp[:, 2:].tolist(), strict=True)}
    kind = node_i[:, 0].copy()
    node_sub = np.empty(n, np.int64)
    if not K.resolve_ids(buf, np.ascontiguousarray(sub_sp[:, :2]), node_i[:, 1].copy(), node_i[:, 2].copy(),
                         node_sub):
        raise _Fallback  # a repeated subtask id
    if ((kind == 2) & (node_sub < 0)).any():
        raise _Fallback  # an unknown subtask
    no = len(out_sp)
    q_s = np.append(out_sp[:, 0], top[6])
    q_e = np.append(out_sp[:, 1], top[7])
    res = np.empty(no + 1, np.int64)
    if not K.resolve_ids(buf, np.ascontiguousarray(node_sp), q_s, q_e, res):
        raise _Fallback  # a repeated node id
    out_to = res[:no].copy()
    start = int(res[no])
    if start < 0 or (no and out_to.min() < 0):
        raise _Fallback  # unknown start or target

    # -- numbers and structure --------------------------------------------------------------------
    mode_kind = mode_i[:, 0]
    mode_ng = mode_i[:, 1].copy()
    node_m0 = np.zeros(n + 1, np.int64)
    np.cumsum(node_i[:, 3], out=node_m0[1:])
    n_modes = len(mode_cost)
    mode_g0 = np.zeros(n_modes + 1, np.int64)
    np.cumsum(mode_ng, out=mode_g0[1:])
    nx = mode_kind == 1
    fc_next = mode_fc[nx]
    group_fc[mode_g0[:-1][nx]] = np.where(np.isnan(fc_next), 0.0, fc_next)
    group_o0 = np.zeros(len(group_fc) + 1, np.int64)
    np.cumsum(grp_i, out=group_o0[1:])
    if not (_nonneg(mode_cost) and _nonneg(group_fc) and _nonneg(out_cost)):
        raise _Fallback
    if no and not (np.isfinite(out_p).all() and (out_p > 0).all() and (out_p <= 1).all()):
        raise _Fallback
    if not K.group_sums_ok(group_o0, out_p, PROB_TOL):
        raise _Fallback
    node_o0 = np.ascontiguousarray(group_o0[mode_g0[node_m0]])
    order = np.empty(n, np.int64)
    if K.dfs_order(node_o0, out_to, order) != n:
        raise _Fallback  # a cycle: the slow path names it

    node_sub[kind != 2] = -1
    node_auto = node_i[:, 4].copy()
    node_man = node_i[:, 5].copy()
    arrays = _Arrays(ids, kind, sub_ids, node_sub, node_auto, node_man, node_m0, mode_cost, mode_kind == 2,
                     mode_g0, group_fc, group_o0, out_to, out_p, out_cost)
    sw = _switchable(arrays)
    eval_ids = tuple(map(ids.__getitem__, order.tolist()))
    arrays.index = dict(zip(eval_ids, range(n), strict=True))
    arrays.order = order
    task = Task(name=name, start=start_id, subtasks=MappingProxyType(subtasks), nodes=LazyNodes(arrays),
                units=units, source=source, annotations=MappingProxyType({}))
    task._cache["switchable"] = sw
    task._cache["fast_arrays"] = FastArrays(arrays, order, start, sw, eval_ids)
    task._cache["topo"] = eval_ids[::-1]
    task._cache["cyclic"] = False  # the reader takes no file with loops or failure_to
    # Task.total_cost from the arrays (iterating the lazy nodes would build every Node object)
    with np.errstate(over="ignore"):  # an infinite total is refused by the caller, with its message
        task._cache["total_cost"] = float(mode_cost.sum() + group_fc.sum() + out_cost.sum())

    notes = []
    reach = K.reachable_from(start, node_o0, out_to)
    if not reach.all():
        notes.append(f"nodes: unreachable from start: {', '.join(ids[i] for i in np.flatnonzero(~reach))}")
    used = np.bincount(node_sub[node_sub >= 0], minlength=len(sub_ids))
    if (used == 0).any():
        notes.append(f"subtasks: declared but not used by any node: "
                     f"{', '.join(sub_ids[j] for j in np.flatnonzero(used == 0))}")
    return task, notes


class _Arrays:
    """The parsed task in declaration order (nodes, their modes, groups, outcomes)."""

    __slots__ = ("ids", "kind", "sub_ids", "node_sub", "node_auto", "node_man", "node_m0", "mode_cost",
                 "grouped", "mode_g0", "group_fc", "group_o0", "out_to", "out_p", "out_cost", "index", "order")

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
    group_o0: np.ndarray
    out_to: np.ndarray
    out_p: np.ndarray
    out_cost: np.ndarray
    index: dict[str, int]  # node id -> evaluation position
    order: np.ndarray  # declaration index per evaluation position

    def __init__(self, *values):
        for name, v in zip(self.__slots__, values, strict=False):
            setattr(self, name, v)


def _switchable(a: _Arrays) -> tuple[str, ...]:
    both = (a.node_auto >= 0) & (a.node_man >= 0)
    used = np.zeros(len(a.sub_ids), np.bool_)
    used[a.node_sub[both]] = True
    return tuple(a.sub_ids[j] for j in np.flatnonzero(used))


class FastArrays:
    """What the fast reader hands to :func:`vaplan.engine.compile_task`: the parsed arrays in
    declaration order (``arrays``: node kinds, modes ``node_m0``/``node_auto``/``node_man``/``node_sub``,
    ``mode_cost``, ``mode_g0``, ``group_fc``, ``group_o0``, ``out_to``, ``out_p``, ``out_cost``), the
    evaluation ``order`` (declaration index per evaluation position), the ``start`` declaration index,
    the switchable subtasks and the node ids in evaluation order."""

    __slots__ = ("arrays", "order", "start", "switchable", "eval_ids")

    def __init__(self, arrays, order, start, switchable, eval_ids):
        self.arrays, self.order, self.start = arrays, order, start
        self.switchable, self.eval_ids = switchable, eval_ids


class LazyNodes(Mapping):
    """A read-only mapping node id -> :class:`~vaplan.model.Node` over the parsed arrays, building
    (and keeping) each node on first access; iteration order is declaration order."""

    __slots__ = ("_a", "_built")

    def __init__(self, arrays: _Arrays):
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
        if a.kind[d] == 0:
            return Node(nid, "goal", annotations=MappingProxyType({}))
        if a.kind[d] == 1:
            return Node(nid, "fixed", modes=MappingProxyType({FIXED: self._mode(m0)}),
                        annotations=MappingProxyType({}))
        modes: dict[str, Mode] = {}
        if a.node_auto[d] >= 0:
            modes[AUTONOMOUS] = self._mode(int(a.node_auto[d]))
        if a.node_man[d] >= 0:
            modes[MANUAL] = self._mode(int(a.node_man[d]))
        return Node(nid, "assignable", subtask=a.sub_ids[a.node_sub[d]], modes=MappingProxyType(modes),
                    annotations=MappingProxyType({}))

    def _mode(self, m: int) -> Mode:
        a = self._a
        ids = a.ids
        groups = []
        for g in range(int(a.mode_g0[m]), int(a.mode_g0[m + 1])):
            o0, o1 = int(a.group_o0[g]), int(a.group_o0[g + 1])
            outs = tuple(Outcome(ids[t], p, c, MappingProxyType({})) for t, p, c in zip(
                a.out_to[o0:o1].tolist(), a.out_p[o0:o1].tolist(), a.out_cost[o0:o1].tolist(), strict=True))
            groups.append(Group(outs, float(a.group_fc[g]), None, MappingProxyType({})))
        return Mode(float(a.mode_cost[m]), tuple(groups), grouped=bool(a.grouped[m]),
                    annotations=MappingProxyType({}))

    def _derived(self, key: str) -> Any:
        """Derived structure of :class:`~vaplan.model.Task` computed from the arrays (or ``None``)."""
        a = self._a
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

