"""Fast path of the JSON reader: a strict Numba reader (:mod:`vaplan.model._fastkernels`) into the
flat arrays of :mod:`vaplan.model._arrays`.

:func:`fast_load_json` accepts exactly the plain ``vaplan/1`` JSON documents (no annotations, ids
written as ASCII strings without escapes; loops and ``failure_to`` included) and returns ``None`` for
anything else -- a syntax error, a duplicate key, a rule broken, a feature it does not handle -- so
that the caller falls back to the stdlib reader and :func:`vaplan.model._validate.validate`, which
produce the error messages. Whatever it accepts, it accepts with the validator's rules, checked on
the arrays, so the task equals the slow path's (its nodes built lazily, see
:func:`vaplan.model._arrays.build_task`).
"""

from __future__ import annotations

import warnings

import numpy as np

from vaplan.errors import VaplanWarning
from vaplan.model._arrays import ASSIGNABLE, LazyNodes, TaskArrays, build_task, check_values
from vaplan.model._task import Task

__all__ = ["fast_load_json", "LazyNodes"]

_BOM = b"\xef\xbb\xbf"

#: Smallest JSON document (bytes) that :func:`vaplan.load_task` / :func:`vaplan.loads_task` hand to
#: the fast reader: below it the stdlib reader is quicker than loading the compiled reader (and the
#: first use of the compiled reader on a machine compiles it, ~20 s, cached afterwards).
MIN_BYTES = 1 << 20


class _Fallback(Exception):
    """The fast path does not take this document (the slow path decides)."""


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
    from vaplan.model._validate import FORMAT, PROB_TOL

    buf = np.frombuffer(data, dtype=np.uint8)
    A = _parse(buf)
    top = A.top.tolist()
    if top[0] >= 0 and _text(data, top[0], top[1]) != FORMAT:
        raise _Fallback
    name = _text(data, top[2], top[3])
    units = _text(data, top[4], top[5]) if top[4] >= 0 else None

    # -- ids --------------------------------------------------------------------------------------
    node_sp, sub_sp = A.node_sp, A.sub_sp
    if (node_sp[:, 1] <= node_sp[:, 0]).any() or (sub_sp[:, 1] <= sub_sp[:, 0]).any():
        raise _Fallback  # an empty id
    ids = _strings(buf, node_sp)
    sub_ids = _strings(buf, sub_sp)
    descs = _strings(buf, np.where(sub_sp[:, 2:] < 0, 0, sub_sp[:, 2:]))
    subtasks = {k: ("" if s < 0 else d) for k, d, s in zip(sub_ids, descs, sub_sp[:, 2].tolist(), strict=True)}
    kind = A.node_i[:, 0].copy()
    assignable = kind == ASSIGNABLE
    (node_sub,) = _resolve(buf, sub_sp, np.where(assignable[:, None], A.node_i[:, 1:3], -1))
    out_to, group_to, start = _resolve(buf, node_sp, A.out_sp, A.grp_i[:, 1:3], np.array([top[6:8]]))

    # -- numbers and structure --------------------------------------------------------------------
    num = _Numbers(data, A)
    node_m0 = np.zeros(len(ids) + 1, np.int64)
    np.cumsum(A.node_i[:, 3], out=node_m0[1:])
    mode_g0 = np.zeros(len(num.mode_cost) + 1, np.int64)
    np.cumsum(A.mode_i[:, 1], out=mode_g0[1:])
    one_group = A.mode_i[:, 0] == 1
    fc_next = num.mode_fc[one_group]
    num.group_fc[mode_g0[:-1][one_group]] = np.where(np.isnan(fc_next), 0.0, fc_next)
    group_o0 = np.zeros(len(num.group_fc) + 1, np.int64)
    np.cumsum(A.grp_i[:, 0], out=group_o0[1:])
    node_sub[~assignable] = -1
    arrays = TaskArrays(ids=ids, kind=kind, sub_ids=sub_ids, node_sub=node_sub, node_auto=A.node_i[:, 4].copy(),
                        node_man=A.node_i[:, 5].copy(), node_m0=node_m0, mode_cost=num.mode_cost,
                        grouped=A.mode_i[:, 0] == 2, mode_g0=mode_g0, group_fc=num.group_fc, group_to=group_to,
                        group_o0=group_o0, out_to=out_to, out_p=num.out_p, out_cost=num.out_cost)
    if check_values(arrays, PROB_TOL) is not None:
        raise _Fallback  # the slow path names every problem
    return build_task(arrays, name=name, start=int(start[0]), units=units, subtasks=subtasks, source=source)
