"""Fast path of the JSON reader: a strict Numba reader into flat arrays, lazily built nodes.

:func:`fast_load_json` accepts exactly the plain ``vaplan/1`` JSON documents (no annotations, ids
written as ASCII strings without escapes; loops and ``failure_to`` included) and returns ``None`` for
anything else -- a syntax error, a duplicate key, a rule broken, a feature it does not handle -- so
that the caller falls back to the stdlib reader and :func:`vaplan.model._validate.validate`, which
produce the error messages. Whatever it accepts, it accepts with the validator's rules (the module
docstring and :data:`~vaplan.model._validate.SCHEMA` there), checked on the arrays, so the task
equals the slow path's.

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


def _parse(buf: np.ndarray):
    """The document read by the compiled reader (:class:`~vaplan.model._fastkernels.ParseArrays`,
    each array cut to the rows used)."""
    from vaplan.model import _fastkernels as K

    n_obj, n_col = K.count_bytes(buf)
    for cap in (1 << 16, n_col):
        A = K.parse_arrays(n_obj, n_col, cap)
        status = K.parse_json_task(buf, A)
        if status != K.PARSE_MORE_ROOM:
            break
    if status != K.PARSE_OK:
        raise _Fallback
    ns, nn, nm, ng, no, nd = A.count.tolist()
    return A._replace(sub_sp=A.sub_sp[:ns], node_sp=A.node_sp[:nn], node_i=A.node_i[:nn], mode_f=A.mode_f[:nm],
                      mode_i=A.mode_i[:nm], grp_f=A.grp_f[:ng], grp_i=A.grp_i[:ng],
                      out_sp=A.out_sp[:no], out_f=A.out_f[:no], deferred=A.deferred[:nd])


def _strings(buf: np.ndarray, sp: np.ndarray) -> list[str]:
    """The ASCII strings at the spans ``sp[:, 0:2]`` (decoded at once, not one by one)."""
    from vaplan.model import _fastkernels as K

    if not len(sp):
        return []
    return K.gather_spans(buf, np.ascontiguousarray(sp[:, :2])).tobytes().decode("ascii").split("\n")[:-1]


def _text(data: bytes, s: int, e: int) -> str:
    return data[s:e].decode("ascii")


class _Numbers:
    """The parsed numbers (own copies), deferred ones converted by Python's ``float()``."""

    def __init__(self, data: bytes, A):
        self.mode_cost = A.mode_f[:, 0].copy()
        self.mode_fc = A.mode_f[:, 1].copy()
        self.group_fc = A.grp_f[:, 0].copy()
        self.out_p = A.out_f[:, 0].copy()
        self.out_cost = A.out_f[:, 1].copy()
        if len(A.deferred):
            targets = (self.mode_cost, self.mode_fc, self.group_fc, self.out_p, self.out_cost)
            for tgt, idx, s, e in A.deferred.tolist():
                targets[tgt][idx] = float(_text(data, s, e))


def _resolve(buf: np.ndarray, key_sp: np.ndarray, *queries: np.ndarray) -> list[np.ndarray]:
    """Each array of query spans (rows ``[start, end)``, ``-1`` = none) -> key index (``-1`` for
    none); gives up on a repeated key or an unknown id."""
    from vaplan.model import _fastkernels as K

    table, dup = K.index_ids(buf, key_sp)
    if dup >= 0:
        raise _Fallback  # a repeated id: the slow path names it
    out = []
    for q in queries:
        res = np.empty(len(q), np.int64)
        if K.lookup_ids(buf, table, q, res):
            raise _Fallback  # an unknown id
        out.append(res)
    return out


def _build(data: bytes, source: str) -> tuple[Task, list[str]]:
    from vaplan.model import _fastkernels as K
    from vaplan.model._validate import FORMAT, PROB_TOL

    buf = np.frombuffer(data, dtype=np.uint8)
    A = _parse(buf)
    top = A.top.tolist()
    if top[0] >= 0 and _text(data, top[0], top[1]) != FORMAT:
        raise _Fallback
    name = _text(data, top[2], top[3])
    units = _text(data, top[4], top[5]) if top[4] >= 0 else None
    start_id = _text(data, top[6], top[7])

    # -- ids --------------------------------------------------------------------------------------
    node_sp, sub_sp = A.node_sp, A.sub_sp
    if (node_sp[:, 1] <= node_sp[:, 0]).any() or (sub_sp[:, 1] <= sub_sp[:, 0]).any():
        raise _Fallback  # an empty id
    ids = _strings(buf, node_sp)
    sub_ids = _strings(buf, sub_sp)
    descs = _strings(buf, np.where(sub_sp[:, 2:] < 0, 0, sub_sp[:, 2:]))
    subtasks = {k: ("" if s < 0 else d) for k, d, s in zip(sub_ids, descs, sub_sp[:, 2].tolist(), strict=True)}
    kind = A.node_i[:, 0].copy()
    assignable = kind == K.ASSIGNABLE
    (node_sub,) = _resolve(buf, sub_sp, np.where(assignable[:, None], A.node_i[:, 1:3], -1))
    n, no = len(ids), len(A.out_sp)
    out_to, group_to, start = _resolve(buf, node_sp, A.out_sp, A.grp_i[:, 1:3], np.array([top[6:8]]))
    start = int(start[0])

    # -- numbers and structure --------------------------------------------------------------------
    num = _Numbers(data, A)
    node_m0 = np.zeros(n + 1, np.int64)
    np.cumsum(A.node_i[:, 3], out=node_m0[1:])
    mode_g0 = np.zeros(len(num.mode_cost) + 1, np.int64)
    np.cumsum(A.mode_i[:, 1], out=mode_g0[1:])
    one_group = A.mode_i[:, 0] == 1
    fc_next = num.mode_fc[one_group]
    num.group_fc[mode_g0[:-1][one_group]] = np.where(np.isnan(fc_next), 0.0, fc_next)
    group_o0 = np.zeros(len(num.group_fc) + 1, np.int64)
    np.cumsum(A.grp_i[:, 0], out=group_o0[1:])
    if not (_nonneg(num.mode_cost) and _nonneg(num.group_fc) and _nonneg(num.out_cost)):
        raise _Fallback
    out_p = num.out_p
    if no and not (np.isfinite(out_p).all() and (out_p > 0).all() and (out_p <= 1).all()):
        raise _Fallback
    psum = K.group_sums(group_o0, out_p)
    if (psum > 1 + PROB_TOL).any():
        raise _Fallback
    node_auto = A.node_i[:, 4].copy()
    node_man = A.node_i[:, 5].copy()
    succ_0, succ = K.successors(kind, node_m0, node_auto, node_man, mode_g0, group_o0, out_to, group_to)
    order = np.empty(n, np.int64)
    cyclic = bool(K.dfs_order(succ_0, succ, order))

    node_sub[~assignable] = -1
    arrays = _Arrays(ids=ids, kind=kind, sub_ids=sub_ids, node_sub=node_sub, node_auto=node_auto,
                     node_man=node_man, node_m0=node_m0, mode_cost=num.mode_cost, grouped=A.mode_i[:, 0] == 2,
                     mode_g0=mode_g0, group_fc=num.group_fc, group_to=group_to,
                     group_fail=np.maximum(0.0, 1.0 - psum), group_o0=group_o0, out_to=out_to, out_p=out_p,
                     out_cost=num.out_cost)
    sw = _switchable(arrays)
    by_decl = np.empty(n, object)
    by_decl[:] = ids
    eval_ids = tuple(by_decl[order].tolist())
    arrays.index = EvalIndex(eval_ids)
    arrays.order = order
    task = Task(name=name, start=start_id, subtasks=MappingProxyType(subtasks), nodes=LazyNodes(arrays),
                units=units, source=source, annotations=MappingProxyType({}))
    task._cache["switchable"] = sw
    task._cache["fast_arrays"] = FastArrays(arrays, order, start, sw, eval_ids, cyclic)
    task._cache["topo"] = eval_ids[::-1]
    task._cache["cyclic"] = cyclic
    # Task.total_cost from the arrays (iterating the lazy nodes would build every Node object)
    with np.errstate(over="ignore"):  # an infinite total is refused by the caller, with its message
        task._cache["total_cost"] = float(num.mode_cost.sum() + num.group_fc.sum() + num.out_cost.sum())
    reach = K.reachable_from(start, succ_0, succ)
    return task, _notes(arrays, reach)


def _notes(a: _Arrays, reach: np.ndarray) -> list[str]:
    """The warnings of :func:`vaplan.model.lint`, from the arrays."""
    notes = []
    if not reach.all():
        notes.append(f"nodes: unreachable from start: {', '.join(a.ids[i] for i in np.flatnonzero(~reach))}")
    used = np.bincount(a.node_sub[a.node_sub >= 0], minlength=len(a.sub_ids))
    if (used == 0).any():
        notes.append(f"subtasks: declared but not used by any node: "
                     f"{', '.join(a.sub_ids[j] for j in np.flatnonzero(used == 0))}")
    return notes


class _Arrays:
    """The parsed task in declaration order: nodes (``ids``, ``kind``, subtask ``node_sub``, modes
    ``node_m0:node_m0[d+1]``, ``node_auto`` / ``node_man`` or -1), modes (``mode_cost``,
    ``grouped``, groups ``mode_g0``), groups (``group_fc``, ``failure_to`` node ``group_to`` or -1,
    failure probability ``group_fail``, outcomes ``group_o0``), outcomes (``out_to``, ``out_p``,
    ``out_cost``); ``index`` (id -> evaluation position) and ``order`` (evaluation position ->
    declaration index) once known."""

    __slots__ = ("ids", "kind", "sub_ids", "node_sub", "node_auto", "node_man", "node_m0", "mode_cost",
                 "grouped", "mode_g0", "group_fc", "group_to", "group_fail", "group_o0", "out_to", "out_p",
                 "out_cost", "index", "order")

    def __init__(self, **values):
        for name, v in values.items():
            setattr(self, name, v)


def _switchable(a: _Arrays) -> tuple[str, ...]:
    both = (a.node_auto >= 0) & (a.node_man >= 0)
    used = np.zeros(len(a.sub_ids), np.bool_)
    used[a.node_sub[both]] = True
    return tuple(a.sub_ids[j] for j in np.flatnonzero(used))


class FastArrays:
    """What the fast reader hands to :func:`vaplan.engine.compile_task`: the parsed ``arrays`` in
    declaration order (:class:`_Arrays`), the evaluation ``order`` (declaration index per evaluation
    position), the ``start`` declaration index, the switchable subtasks, the node ids in evaluation
    order, and whether the graph has a loop."""

    __slots__ = ("arrays", "order", "start", "switchable", "eval_ids", "cyclic")

    def __init__(self, arrays, order, start, switchable, eval_ids, cyclic):
        self.arrays, self.order, self.start = arrays, order, start
        self.switchable, self.eval_ids, self.cyclic = switchable, eval_ids, cyclic


class EvalIndex(Mapping):
    """Node id -> evaluation position, the dict built on first use (a million-node task that is
    only evaluated never needs it)."""

    __slots__ = ("_ids", "_index")

    def __init__(self, eval_ids: tuple[str, ...]):
        self._ids = eval_ids
        self._index: dict[str, int] | None = None

    def _dict(self) -> dict[str, int]:
        if self._index is None:
            self._index = dict(zip(self._ids, range(len(self._ids)), strict=True))
        return self._index

    def __getitem__(self, key: str) -> int:
        return self._dict()[key]

    def __contains__(self, key: object) -> bool:
        return key in self._dict()

    def __iter__(self) -> Iterator[str]:
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)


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
            to = int(a.group_to[g])
            groups.append(Group(outs, float(a.group_fc[g]), None if to < 0 else ids[to], MappingProxyType({})))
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
            out = {}
            for j in np.flatnonzero((auto | man) & ~sw).tolist():
                out[a.sub_ids[j]] = "mixed" if auto[j] and man[j] else (AUTONOMOUS if auto[j] else MANUAL)
            return MappingProxyType(out)
        return None

