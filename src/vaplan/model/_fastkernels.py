"""Numba kernels of the fast JSON loader (:mod:`vaplan.model._fast`).

- :func:`parse_json_task`: a strict one-pass reader of plain ``vaplan/1`` JSON into flat arrays
  (:class:`ParseArrays`); anything it does not take -- escapes or non-ASCII in strings, unknown or
  repeated keys, wrong types -- makes it give up, and the caller falls back to the stdlib reader and
  the validator, which name the problem;
- :func:`count_bytes`: upper bounds of the objects and members, to size the arrays;
- :func:`gather_spans`: byte spans joined by newlines (the ids, decoded by Python at once);
- :func:`index_ids`, :func:`lookup_ids`: id spans -> declaration index through an open-addressing
  hash table (FNV-1a), finding repeated and unknown ids;
- :func:`successors`: every node's successors in the order of
  :meth:`vaplan.model.Node.successors` (modes autonomous then manual, each group's outcomes then
  its ``failure_to``), as a CSR list;
- :func:`dfs_order`: the iterative depth-first search of :func:`vaplan.model._task._topological_order`,
  giving the same post-order (= the compiled evaluation order) and whether a back edge (a loop) exists;
- :func:`reachable_from`: the nodes reachable from start (for the unreachable-node warning);
- :func:`group_sums`: each group's probability sum, added left to right as the validator adds it.

The reader returns raw arrays in declaration order; :func:`vaplan.engine.compile_task` lays them out
for the engine, so the model imports nothing of the engine.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numba as nb
import numpy as np

from vaplan.model._arrays import ASSIGNABLE, FIXED_STEP, GOAL

_JIT: dict[str, Any] = {"cache": True, "nogil": True, "boundscheck": False}
#: the reader's helpers allocate nothing: without reference counting their array arguments, each
#: call is a plain call (with it, every call pays atomic increments on every array it is given)
_NO_NRT: dict[str, Any] = {**_JIT, "_nrt": False}

_FNV_OFFSET = np.uint64(14695981039346656037)
_FNV_PRIME = np.uint64(1099511628211)


# -- graph structure -----------------------------------------------------------------------------
@nb.njit(**_JIT)
def successors(kind, node_m0, node_auto, node_man, mode_g0, group_o0, out_to, group_to):
    """``(succ_0, succ)``: node ``d``'s successors are ``succ[succ_0[d]:succ_0[d+1]]`` (declaration
    indices, repeats kept), in the order of :meth:`vaplan.model.Node.successors`."""
    n = kind.shape[0]
    succ_0 = np.empty(n + 1, np.int64)
    cap = out_to.shape[0]
    for g in range(group_to.shape[0]):
        if group_to[g] >= 0:
            cap += 1
    succ = np.empty(cap, np.int64)
    k = 0
    succ_0[0] = 0
    for d in range(n):
        for which in range(2):
            if kind[d] == 0:
                break
            if kind[d] == 1:
                m = node_m0[d] if which == 0 else -1
            else:
                m = node_auto[d] if which == 0 else node_man[d]
            if m < 0:
                continue
            for g in range(mode_g0[m], mode_g0[m + 1]):
                for o in range(group_o0[g], group_o0[g + 1]):
                    succ[k] = out_to[o]
                    k += 1
                if group_to[g] >= 0:
                    succ[k] = group_to[g]
                    k += 1
        succ_0[d + 1] = k
    return succ_0, succ


@nb.njit(**_JIT)
def dfs_order(succ_0, succ, order):
    """Fill ``order`` with the DFS post-order (roots in declaration order, successors in order,
    nodes already seen skipped); return whether a back edge (a loop) was met."""
    n = succ_0.shape[0] - 1
    state = np.zeros(n, np.int8)
    stack = np.empty(n, np.int64)
    ptr = np.empty(n, np.int64)
    k = 0
    loop = False
    for root in range(n):
        if state[root] != 0:
            continue
        top = 0
        stack[0] = root
        ptr[0] = succ_0[root]
        state[root] = 1
        while top >= 0:
            v = stack[top]
            p = ptr[top]
            end = succ_0[v + 1]
            pushed = False
            while p < end:
                t = succ[p]
                p += 1
                s = state[t]
                if s == 1:
                    loop = True
                elif s == 0:
                    ptr[top] = p
                    state[t] = 1
                    top += 1
                    stack[top] = t
                    ptr[top] = succ_0[t]
                    pushed = True
                    break
            if not pushed:
                state[v] = 2
                order[k] = v
                k += 1
                top -= 1
    return loop


@nb.njit(**_JIT)
def reachable_from(start, succ_0, succ):
    """Boolean mask of the nodes reachable from ``start``."""
    n = succ_0.shape[0] - 1
    seen = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    seen[start] = True
    stack[0] = start
    top = 1
    while top > 0:
        top -= 1
        v = stack[top]
        for p in range(succ_0[v], succ_0[v + 1]):
            t = succ[p]
            if not seen[t]:
                seen[t] = True
                stack[top] = t
                top += 1
    return seen


@nb.njit(**_JIT)
def group_sums(group_o0, out_p):
    """Each group's probabilities summed left to right from 0 (as ``sum`` and the validator do)."""
    n = group_o0.shape[0] - 1
    out = np.empty(n, np.float64)
    for g in range(n):
        total = 0.0
        for o in range(group_o0[g], group_o0[g + 1]):
            total += out_p[o]
        out[g] = total
    return out


# -- the strict JSON reader ----------------------------------------------------------------------
#: status codes of :func:`parse_json_task`
PARSE_OK = 0
PARSE_GIVE_UP = 1
PARSE_MORE_ROOM = 2  # the deferred-number table is full: call again with a bigger one

# positions returned by the readers below: >= 0 on success, else one of these
_GIVE_UP = -1
_MORE_ROOM = -2

_KEYS = ("format", "name", "units", "start", "subtasks", "nodes", "goal", "fixed", "subtask", "autonomous",
         "manual", "cost", "next", "failure_cost", "failure_to", "groups", "to", "p")
(K_FORMAT, K_NAME, K_UNITS, K_START, K_SUBTASKS, K_NODES, K_GOAL, K_FIXED, K_SUBTASK, K_AUTO, K_MAN,
 K_COST, K_NEXT, K_FC, K_FTO, K_GROUPS, K_TO, K_P) = range(len(_KEYS))
_KEY_BYTES = np.frombuffer("".join(_KEYS).encode(), np.uint8).copy()
_KEY_OFF = np.cumsum(np.array([0] + [len(k) for k in _KEYS], np.int64))
_POW10 = np.array([10.0 ** k for k in range(23)], np.float64)
_TWO53 = 1 << 53

#: deferred-number targets (numbers not read exactly here are converted by Python's float())
D_MODE_COST, D_MODE_FC, D_GROUP_FC, D_OUT_P, D_OUT_COST = range(5)
#: counters in :attr:`ParseArrays.count`
C_SUB, C_NODE, C_MODE, C_GROUP, C_OUT, C_DEFER = range(6)


class ParseArrays(NamedTuple):
    """What :func:`parse_json_task` fills, in declaration order (spans are byte offsets
    ``[start, end)`` into the document, ``-1`` for absent).

    ``top``: spans of format, name, units, start (units ``-2`` = null); ``sub_sp[j]``: key span,
    description span; ``node_sp[d]``: id span, value span; ``node_i[d]``: kind (:data:`GOAL`,
    :data:`FIXED_STEP`, :data:`ASSIGNABLE`), subtask span, number of modes, autonomous and manual
    mode index; ``mode_f[m]``: cost, failure cost (NaN when absent); ``mode_i[m]``: 1 next /
    2 groups, number of groups, ``failure_to`` span; ``grp_f[g]``: failure cost; ``grp_i[g]``:
    number of outcomes, ``failure_to`` span; ``out_sp[o]``: target span;
    ``out_f[o]``: p, cost; ``deferred[k]``: (target, index, span) of a number Python converts;
    ``count``: rows used of each (:data:`C_SUB` ... :data:`C_DEFER`).
    """

    top: np.ndarray
    sub_sp: np.ndarray
    node_sp: np.ndarray
    node_i: np.ndarray
    mode_f: np.ndarray
    mode_i: np.ndarray
    grp_f: np.ndarray
    grp_i: np.ndarray
    out_sp: np.ndarray
    out_f: np.ndarray
    deferred: np.ndarray
    count: np.ndarray  # type: ignore[assignment]  # the field, not tuple.count (numba reads it by name)


def parse_arrays(n_objects: int, n_members: int, n_deferred: int) -> ParseArrays:
    """Arrays for a document of at most ``n_objects`` objects and ``n_members`` members (pages
    never written cost no memory)."""
    return ParseArrays(top=np.full(8, -1, np.int64), sub_sp=np.empty((n_members, 4), np.int64),
                       node_sp=np.empty((n_objects, 4), np.int64), node_i=np.empty((n_objects, 6), np.int64),
                       mode_f=np.empty((n_objects, 2), np.float64), mode_i=np.empty((n_objects, 4), np.int64),
                       grp_f=np.empty((n_objects, 1), np.float64), grp_i=np.empty((n_objects, 3), np.int64),
                       out_sp=np.empty((n_objects, 2), np.int64),
                       out_f=np.empty((n_objects, 2), np.float64), deferred=np.empty((n_deferred, 4), np.int64),
                       count=np.zeros(6, np.int64))


@nb.njit(**_JIT)
def count_bytes(buf):
    """``(objects, members)``: the number of ``{`` and ``:`` bytes plus one (upper bounds)."""
    a = 1
    b = 1
    for i in range(buf.shape[0]):
        c = buf[i]
        a += c == 123
        b += c == 58
    return a, b


@nb.njit(**_NO_NRT)
def _ws(buf, i):
    n = buf.shape[0]
    while i < n:
        c = buf[i]
        if c == 32 or c == 10 or c == 13 or c == 9:
            i += 1
        else:
            break
    return i


@nb.njit(**_NO_NRT)
def _string_end(buf, i):
    """``buf[i]`` opens a string: the index of its closing quote, or -1 (escape, control or
    non-ASCII byte, or no end)."""
    n = buf.shape[0]
    if i >= n or buf[i] != 34:
        return -1
    j = i + 1
    while j < n:
        c = buf[j]
        if c == 34:
            return j
        if c == 92 or c < 32 or c >= 128:
            return -1
        j += 1
    return -1


@nb.njit(**_NO_NRT)
def _literal(buf, i, word):
    """Whether the bytes at ``buf[i]`` spell ``word`` (``null``, ``true``)."""
    if i + word.shape[0] > buf.shape[0]:
        return False
    for t in range(word.shape[0]):
        if buf[i + t] != word[t]:
            return False
    return True


_NULL = np.frombuffer(b"null", np.uint8).copy()
_TRUE = np.frombuffer(b"true", np.uint8).copy()


@nb.njit(**_NO_NRT)
def _key_code(buf, s, e):
    ln = e - s
    for k in range(_KEY_OFF.shape[0] - 1):
        k0 = _KEY_OFF[k]
        if _KEY_OFF[k + 1] - k0 != ln:
            continue
        same = True
        for t in range(ln):
            if buf[s + t] != _KEY_BYTES[k0 + t]:
                same = False
                break
        if same:
            return k
    return -1


@nb.njit(**_NO_NRT)
def _key(buf, i):
    """An object key and its colon at ``buf[i]``: ``(key code, position of the value)``; the code is
    -1 for a key not in :data:`_KEYS` and -2 when the bytes are not a key and a colon."""
    e = _string_end(buf, i)
    if e < 0:
        return -2, i
    k = _key_code(buf, i + 1, e)
    j = _ws(buf, e + 1)
    if j >= buf.shape[0] or buf[j] != 58:
        return -2, j
    return k, _ws(buf, j + 1)


@nb.njit(**_NO_NRT)
def _next(buf, i, close):
    """After a member: ``(1, next member)`` at a comma, ``(0, i)`` at ``close``, else ``(-1, i)``."""
    i = _ws(buf, i)
    if i < buf.shape[0]:
        if buf[i] == 44:
            return 1, _ws(buf, i + 1)
        if buf[i] == close:
            return 0, i
    return -1, i


@nb.njit(**_NO_NRT)
def _open(buf, i, brace):
    """``buf[i]`` opens an object (``brace`` 123) or list (91): the position of its first member,
    or -1; ``(position, empty)``."""
    if i >= buf.shape[0] or buf[i] != brace:
        return -1, False
    i = _ws(buf, i + 1)
    return i, i < buf.shape[0] and buf[i] == brace + 2


@nb.njit(**_NO_NRT)
def _number(buf, i):
    """A JSON number at ``buf[i]``: ``(end, value, exact)``; ``end = -1`` if it is not one.
    ``exact`` is False when the value must come from Python's ``float()`` of the text."""
    n = buf.shape[0]
    j = i
    neg = False
    if j < n and buf[j] == 45:  # '-'
        neg = True
        j += 1
    if j >= n or not (48 <= buf[j] <= 57):
        return -1, 0.0, False
    m = 0
    sig = 0  # significant digits taken into m
    drop = 0  # integer digits not taken (too many)
    if buf[j] == 48:
        j += 1
        if j < n and 48 <= buf[j] <= 57:
            return -1, 0.0, False  # leading zero
    else:
        while j < n and 48 <= buf[j] <= 57:
            if sig < 18:
                m = m * 10 + (buf[j] - 48)
                sig += 1
            else:
                drop += 1
            j += 1
    is_int = True
    frac = 0
    if j < n and buf[j] == 46:  # '.'
        is_int = False
        j += 1
        if j >= n or not (48 <= buf[j] <= 57):
            return -1, 0.0, False
        while j < n and 48 <= buf[j] <= 57:
            d = buf[j] - 48
            if m == 0 and d == 0:
                frac += 1  # leading zeros of the fraction
            elif sig < 18:
                m = m * 10 + d
                sig += 1
                frac += 1
            else:
                drop += 1  # a digit beyond 18: not exact here
            j += 1
    exp = 0
    if j < n and (buf[j] == 101 or buf[j] == 69):  # 'e' 'E'
        is_int = False
        j += 1
        eneg = False
        if j < n and (buf[j] == 43 or buf[j] == 45):
            eneg = buf[j] == 45
            j += 1
        if j >= n or not (48 <= buf[j] <= 57):
            return -1, 0.0, False
        while j < n and 48 <= buf[j] <= 57:
            if exp < 100000:
                exp = exp * 10 + (buf[j] - 48)
            j += 1
        if eneg:
            exp = -exp
    if drop > 0 or m > _TWO53:
        return j, 0.0, False
    if m == 0:
        return j, (-0.0 if (neg and not is_int) else 0.0), True
    e10 = exp - frac
    if e10 < -22 or e10 > 22:
        return j, 0.0, False
    v = float(m)
    if e10 >= 0:
        v = v * _POW10[e10]
    else:
        v = v / _POW10[-e10]
    return j, (-v if neg else v), True


@nb.njit(**_NO_NRT)
def _value_number(buf, i, target, arr, row, col, deferred, C):
    """Read a number into ``arr[row, col]`` (or defer it as ``target``, ``row``): the end position,
    :data:`_GIVE_UP`, or :data:`_MORE_ROOM` when the deferred table is full."""
    end, v, exact = _number(buf, i)
    if end < 0:
        return _GIVE_UP
    if exact:
        arr[row, col] = v
    else:
        k = C[C_DEFER]
        if k >= deferred.shape[0]:
            return _MORE_ROOM
        deferred[k, 0] = target
        deferred[k, 1] = row
        deferred[k, 2] = i
        deferred[k, 3] = end
        C[C_DEFER] = k + 1
        arr[row, col] = 0.0
    return end


@nb.njit(**_NO_NRT)
def _span(buf, i, sp, row, col):
    """A string value at ``buf[i]`` into ``sp[row, col:col+2]`` (its inner span): the end position."""
    e = _string_end(buf, i)
    if e < 0:
        return _GIVE_UP
    sp[row, col] = i + 1
    sp[row, col + 1] = e
    return e + 1


@nb.njit(**_NO_NRT)
def _outcomes(buf, i, out_sp, out_f, deferred, C):
    """A list of outcome objects at ``buf[i]`` (from index ``C[C_OUT]`` on): ``(end position,
    count)``. One function for the list and its objects: the hottest loop of the reader."""
    i, empty = _open(buf, i, 91)
    if i < 0:
        return _GIVE_UP, 0
    if empty:
        return i + 1, 0
    cnt = 0
    while True:
        i, empty = _open(buf, i, 123)
        o = C[C_OUT]
        if i < 0 or empty or o >= out_sp.shape[0]:
            return _GIVE_UP, 0
        out_sp[o, 0] = -1
        out_f[o, 1] = 0.0
        seen = 0
        while True:
            k, i = _key(buf, i)
            if k < 0 or (seen >> k) & 1:
                return _GIVE_UP, 0
            seen |= 1 << k
            if k == K_TO:
                e = _string_end(buf, i)
                if e < 0:
                    return _GIVE_UP, 0
                out_sp[o, 0] = i + 1
                out_sp[o, 1] = e
                i = e + 1
            elif k == K_P:
                i = _value_number(buf, i, D_OUT_P, out_f, o, 0, deferred, C)
            elif k == K_COST:
                i = _value_number(buf, i, D_OUT_COST, out_f, o, 1, deferred, C)
            else:
                return _GIVE_UP, 0
            if i < 0:
                return i, 0
            more, i = _next(buf, i, 125)
            if more == 0:
                break
            if more < 0:
                return _GIVE_UP, 0
        if not ((seen >> K_TO) & 1 and (seen >> K_P) & 1):
            return _GIVE_UP, 0
        C[C_OUT] = o + 1
        cnt += 1
        more, i = _next(buf, i + 1, 93)
        if more == 0:
            return i + 1, cnt
        if more < 0:
            return _GIVE_UP, 0


@nb.njit(**_NO_NRT)
def _new_group(grp_f, grp_i, C):
    """The index of a new group (failure cost 0, no outcomes, no ``failure_to``), or -1 when out
    of room."""
    g = C[C_GROUP]
    if g >= grp_f.shape[0]:
        return -1
    C[C_GROUP] = g + 1
    grp_f[g, 0] = 0.0
    grp_i[g, 0] = 0
    grp_i[g, 1] = -1
    grp_i[g, 2] = -1
    return g


@nb.njit(**_NO_NRT)
def _group(buf, i, grp_f, grp_i, out_sp, out_f, deferred, C):
    """One group object of ``groups`` at ``buf[i]``: the end position."""
    i, empty = _open(buf, i, 123)
    if i < 0 or empty:
        return _GIVE_UP
    g = _new_group(grp_f, grp_i, C)
    if g < 0:
        return _GIVE_UP
    seen = 0
    while True:
        k, i = _key(buf, i)
        if k < 0 or (seen >> k) & 1:
            return _GIVE_UP
        seen |= 1 << k
        if k == K_NEXT:
            i, grp_i[g, 0] = _outcomes(buf, i, out_sp, out_f, deferred, C)
        elif k == K_FC:
            i = _value_number(buf, i, D_GROUP_FC, grp_f, g, 0, deferred, C)
        elif k == K_FTO:
            i = _span(buf, i, grp_i, g, 1)
        else:
            return _GIVE_UP
        if i < 0:
            return i
        more, i = _next(buf, i, 125)
        if more == 0:
            break
        if more < 0:
            return _GIVE_UP
    if not (seen >> K_NEXT) & 1:
        return _GIVE_UP
    return i + 1


@nb.njit(**_NO_NRT)
def _groups(buf, i, grp_f, grp_i, out_sp, out_f, deferred, C):
    """A non-empty ``groups`` list at ``buf[i]``: ``(end position, number of groups)``."""
    i, empty = _open(buf, i, 91)
    if i < 0 or empty:
        return _GIVE_UP, 0  # empty groups: the validator names it
    cnt = 0
    while True:
        i = _group(buf, i, grp_f, grp_i, out_sp, out_f, deferred, C)
        if i < 0:
            return i, 0
        cnt += 1
        more, i = _next(buf, i, 93)
        if more == 0:
            return i + 1, cnt
        if more < 0:
            return _GIVE_UP, 0


@nb.njit(**_NO_NRT)
def _mode(buf, i, mode_f, mode_i, grp_f, grp_i, out_sp, out_f, deferred, C):
    """A mode object at ``buf[i]`` (index ``C[C_MODE]``): the end position."""
    i, empty = _open(buf, i, 123)
    if i < 0 or empty:
        return _GIVE_UP
    m = C[C_MODE]
    if m >= mode_f.shape[0]:
        return _GIVE_UP
    C[C_MODE] = m + 1
    mode_f[m, 0] = 0.0
    mode_f[m, 1] = np.nan
    mode_i[m, 0] = 0
    mode_i[m, 1] = 0
    mode_i[m, 2] = -1
    mode_i[m, 3] = -1
    seen = 0
    one = -1  # the group of `next`
    while True:
        k, i = _key(buf, i)
        if k < 0 or (seen >> k) & 1:
            return _GIVE_UP
        seen |= 1 << k
        if k == K_COST:
            i = _value_number(buf, i, D_MODE_COST, mode_f, m, 0, deferred, C)
        elif k == K_FC:
            i = _value_number(buf, i, D_MODE_FC, mode_f, m, 1, deferred, C)
        elif k == K_FTO:
            i = _span(buf, i, mode_i, m, 2)
        elif k == K_NEXT:
            one = _new_group(grp_f, grp_i, C)
            if one < 0:
                return _GIVE_UP
            i, grp_i[one, 0] = _outcomes(buf, i, out_sp, out_f, deferred, C)
            mode_i[m, 0] = 1
            mode_i[m, 1] = 1
        elif k == K_GROUPS:
            i, mode_i[m, 1] = _groups(buf, i, grp_f, grp_i, out_sp, out_f, deferred, C)
            mode_i[m, 0] = 2
        else:
            return _GIVE_UP
        if i < 0:
            return i
        more, i = _next(buf, i, 125)
        if more == 0:
            break
        if more < 0:
            return _GIVE_UP
    if ((seen >> K_NEXT) & 1) == ((seen >> K_GROUPS) & 1):
        return _GIVE_UP  # not exactly one of next, groups
    if (seen >> K_GROUPS) & 1 and ((seen >> K_FC) & 1 or (seen >> K_FTO) & 1):
        return _GIVE_UP  # failure_cost / failure_to beside groups
    if one >= 0:
        fc = mode_f[m, 1]
        grp_f[one, 0] = 0.0 if np.isnan(fc) else fc  # a deferred one is copied by the caller
        grp_i[one, 1] = mode_i[m, 2]
        grp_i[one, 2] = mode_i[m, 3]
    return i + 1


@nb.njit(**_NO_NRT)
def _node_kind(nseen, n_modes):
    """The kind of a node object with the keys ``nseen`` (a bit set) and modes, or -1."""
    if (nseen >> K_GOAL) & 1:
        return GOAL if nseen == (1 << K_GOAL) else -1
    if (nseen >> K_FIXED) & 1:
        return FIXED_STEP if nseen == (1 << K_FIXED) else -1
    if (nseen >> K_SUBTASK) & 1 and n_modes > 0:
        return ASSIGNABLE
    return -1


@nb.njit(**_NO_NRT)
def _node(buf, i, d, node_i, mode_f, mode_i, grp_f, grp_i, out_sp, out_f, deferred, C):
    """The body of node ``d`` at ``buf[i]``: the end position."""
    i, empty = _open(buf, i, 123)
    if i < 0 or empty:
        return _GIVE_UP
    node_i[d, 1] = -1
    node_i[d, 2] = -1
    node_i[d, 3] = 0
    node_i[d, 4] = -1
    node_i[d, 5] = -1
    nseen = 0
    while True:
        nk, i = _key(buf, i)
        if nk < K_GOAL or nk > K_MAN or (nseen >> nk) & 1:
            return _GIVE_UP
        nseen |= 1 << nk
        if nk == K_GOAL:
            if not _literal(buf, i, _TRUE):
                return _GIVE_UP  # only `true`
            i += 4
        elif nk == K_SUBTASK:
            i = _span(buf, i, node_i, d, 1)
        else:
            mi = C[C_MODE]
            i = _mode(buf, i, mode_f, mode_i, grp_f, grp_i, out_sp, out_f, deferred, C)
            if i < 0:
                return i
            node_i[d, 3] += 1
            if nk == K_AUTO:
                node_i[d, 4] = mi
            elif nk == K_MAN:
                node_i[d, 5] = mi
        if i < 0:
            return i
        more, i = _next(buf, i, 125)
        if more == 0:
            break
        if more < 0:
            return _GIVE_UP
    node_i[d, 0] = _node_kind(nseen, node_i[d, 3])
    if node_i[d, 0] < 0:
        return _GIVE_UP
    return i + 1


@nb.njit(**_NO_NRT)
def _nodes(buf, i, A):
    """The non-empty ``nodes`` object at ``buf[i]``: the end position."""
    i, empty = _open(buf, i, 123)
    if i < 0 or empty:
        return _GIVE_UP  # no nodes: the validator names it
    node_sp, node_i, C = A.node_sp, A.node_i, A.count
    while True:
        d = C[C_NODE]
        if d >= node_sp.shape[0]:
            return _GIVE_UP
        k, i = _id_colon(buf, i, node_sp, d)
        if k < 0:
            return _GIVE_UP
        node_sp[d, 2] = i
        i = _node(buf, i, d, node_i, A.mode_f, A.mode_i, A.grp_f, A.grp_i, A.out_sp, A.out_f, A.deferred, C)
        if i < 0:
            return i
        node_sp[d, 3] = i
        C[C_NODE] = d + 1
        more, i = _next(buf, i, 125)
        if more == 0:
            return i + 1
        if more < 0:
            return _GIVE_UP


@nb.njit(**_NO_NRT)
def _id_colon(buf, i, sp, row):
    """An id key and its colon at ``buf[i]`` into ``sp[row, 0:2]``: ``(0, value position)`` or
    ``(-1, i)``."""
    e = _string_end(buf, i)
    if e < 0:
        return -1, i
    sp[row, 0] = i + 1
    sp[row, 1] = e
    i = _ws(buf, e + 1)
    if i >= buf.shape[0] or buf[i] != 58:
        return -1, i
    return 0, _ws(buf, i + 1)


@nb.njit(**_NO_NRT)
def _subtasks(buf, i, sub_sp, C):
    """The ``subtasks`` object at ``buf[i]`` (descriptions strings or null): the end position."""
    i, empty = _open(buf, i, 123)
    if i < 0:
        return _GIVE_UP
    if empty:
        return i + 1
    while True:
        j = C[C_SUB]
        if j >= sub_sp.shape[0]:
            return _GIVE_UP
        k, i = _id_colon(buf, i, sub_sp, j)
        if k < 0:
            return _GIVE_UP
        if _literal(buf, i, _NULL):
            sub_sp[j, 2] = -1
            sub_sp[j, 3] = -1
            i += 4
        else:
            i = _span(buf, i, sub_sp, j, 2)
            if i < 0:
                return i
        C[C_SUB] = j + 1
        more, i = _next(buf, i, 125)
        if more == 0:
            return i + 1
        if more < 0:
            return _GIVE_UP


@nb.njit(**_NO_NRT)
def _top_text(buf, i, top, slot, nullable):
    """A string member of the document (format, name, units, start) into ``top[2 slot:2 slot+2]``;
    ``null`` (units only) is ``-2``: the end position."""
    if nullable and _literal(buf, i, _NULL):
        top[2 * slot] = -2
        return i + 4
    e = _string_end(buf, i)
    if e < 0:
        return _GIVE_UP
    top[2 * slot] = i + 1
    top[2 * slot + 1] = e
    return e + 1


@nb.njit(**_NO_NRT)
def parse_json_task(buf, A):
    """Read a plain ``vaplan/1`` JSON document into the arrays ``A`` (a :class:`ParseArrays`, see
    there); a ``PARSE_*`` status."""
    n = buf.shape[0]
    i, empty = _open(buf, _ws(buf, 0), 123)
    if i < 0 or empty:
        return PARSE_GIVE_UP
    seen = 0
    while True:
        k, i = _key(buf, i)
        if k < 0 or k > K_NODES or (seen >> k) & 1:
            return PARSE_GIVE_UP
        seen |= 1 << k
        if k == K_SUBTASKS:
            i = _subtasks(buf, i, A.sub_sp, A.count)
        elif k == K_NODES:
            i = _nodes(buf, i, A)
        else:  # format, name, units, start: slots 0-3
            i = _top_text(buf, i, A.top, k, k == K_UNITS)
        if i == _MORE_ROOM:
            return PARSE_MORE_ROOM
        if i < 0:
            return PARSE_GIVE_UP
        more, i = _next(buf, i, 125)
        if more == 0:
            break
        if more < 0:
            return PARSE_GIVE_UP
    if _ws(buf, i + 1) != n:
        return PARSE_GIVE_UP  # trailing data
    for req in (K_NAME, K_START, K_SUBTASKS, K_NODES):
        if not (seen >> req) & 1:
            return PARSE_GIVE_UP
    return PARSE_OK


# -- ids -----------------------------------------------------------------------------------------
@nb.njit(**_JIT)
def gather_spans(buf, sp):
    """The bytes of the spans ``sp[:, 0:2]``, each followed by a newline (ids hold no control
    bytes, so Python splits the decoded text back into the ids)."""
    total = 0
    for r in range(sp.shape[0]):
        total += sp[r, 1] - sp[r, 0] + 1
    out = np.empty(total, np.uint8)
    k = 0
    for r in range(sp.shape[0]):
        for t in range(sp[r, 0], sp[r, 1]):
            out[k] = buf[t]
            k += 1
        out[k] = 10
        k += 1
    return out


@nb.njit(**_NO_NRT)
def _span_hash(buf, s, e):
    h = _FNV_OFFSET
    for t in range(s, e):
        h = (h ^ np.uint64(buf[t])) * _FNV_PRIME
    return h


@nb.njit(**_NO_NRT)
def _span_eq(buf, a0, a1, b0, b1):
    if a1 - a0 != b1 - b0:
        return False
    for t in range(a1 - a0):
        if buf[a0 + t] != buf[b0 + t]:
            return False
    return True


@nb.njit(**_JIT)
def index_ids(buf, key_sp):
    """An open-addressing table of the ids at the spans ``key_sp[:, 0:2]``, one row per slot
    (key index or -1, hash, span), and the first key that repeats an earlier one (-1 when none
    does)."""
    nk = key_sp.shape[0]
    size = 1
    while size < 2 * nk + 2:
        size *= 2
    mask = np.uint64(size - 1)
    table = np.empty((size, 4), np.int64)
    table[:, 0] = -1
    for k in range(nk):
        s, e = key_sp[k, 0], key_sp[k, 1]
        h = _span_hash(buf, s, e)
        slot = h & mask
        while True:
            t = table[slot, 0]
            if t < 0:
                table[slot, 0] = k
                table[slot, 1] = np.int64(h)
                table[slot, 2] = s
                table[slot, 3] = e
                break
            if table[slot, 1] == np.int64(h) and _span_eq(buf, s, e, table[slot, 2], table[slot, 3]):
                return table, k
            slot = (slot + np.uint64(1)) & mask
    return table, -1


@nb.njit(parallel=True, **_JIT)
def lookup_ids(buf, table, q_sp, out):
    """The key index of each query span ``q_sp[:, 0:2]`` into ``out`` (-1 when unknown or the span
    is -1); the number of unknown ids."""
    mask = np.uint64(table.shape[0] - 1)
    unknown = 0
    for q in nb.prange(q_sp.shape[0]):
        s, e = q_sp[q, 0], q_sp[q, 1]
        t = -1
        if s >= 0:
            h = _span_hash(buf, s, e)
            slot = h & mask
            while True:
                t = table[slot, 0]
                if t < 0 or (table[slot, 1] == np.int64(h)
                             and _span_eq(buf, s, e, table[slot, 2], table[slot, 3])):
                    break
                slot = (slot + np.uint64(1)) & mask
            if t < 0:
                unknown += 1
        out[q] = t
    return unknown


# -- loops that never end (vaplan.model._ending), on the arrays ------------------------------------
@nb.njit(**_JIT)
def can_end(kind, node_m0, mode_g0, group_o0, out_to, group_to, group_fail):
    """Per node: whether some mode and group lead, with positive probability, to the end (a goal,
    or a group's failure mass without ``failure_to``): backward reachability from the end over every
    outcome and every ``failure_to`` with failure mass."""
    n = len(kind)
    ends = np.zeros(n, np.bool_)
    pred_0 = np.zeros(n + 1, np.int64)
    for d in range(n):
        if kind[d] == GOAL:
            ends[d] = True
        for m in range(node_m0[d], node_m0[d + 1]):
            for g in range(mode_g0[m], mode_g0[m + 1]):
                if group_fail[g] > 0.0:
                    if group_to[g] < 0:
                        ends[d] = True
                    else:
                        pred_0[group_to[g] + 1] += 1
                for o in range(group_o0[g], group_o0[g + 1]):
                    pred_0[out_to[o] + 1] += 1
    for d in range(n):
        pred_0[d + 1] += pred_0[d]
    pred = np.empty(pred_0[n], np.int64)
    fill = pred_0[:-1].copy()
    for d in range(n):
        for m in range(node_m0[d], node_m0[d + 1]):
            for g in range(mode_g0[m], mode_g0[m + 1]):
                if group_fail[g] > 0.0 and group_to[g] >= 0:
                    pred[fill[group_to[g]]] = d
                    fill[group_to[g]] += 1
                for o in range(group_o0[g], group_o0[g + 1]):
                    pred[fill[out_to[o]]] = d
                    fill[out_to[o]] += 1
    stack = np.empty(n, np.int64)
    top = 0
    for d in range(n):
        if ends[d]:
            stack[top] = d
            top += 1
    while top:
        top -= 1
        t = stack[top]
        for k in range(pred_0[t], pred_0[t + 1]):
            u = pred[k]
            if not ends[u]:
                ends[u] = True
                stack[top] = u
                top += 1
    return ends


@nb.njit(**_JIT)
def may_loop_forever(kind, node_m0, mode_g0, group_o0, out_to, out_p, group_to, group_fail):
    """Whether some choice of mode and group at every node closes a loop that never ends: the greatest
    set of nodes each with a group that cannot abort and stays in the set (its successors: outcomes
    with p > 0, the ``failure_to`` with failure mass) is not empty."""
    n = len(kind)
    n_g = len(group_to)
    owner = np.full(n_g, -1, np.int64)
    stays = np.zeros(n_g, np.bool_)
    count = np.zeros(n, np.int64)
    users_0 = np.zeros(n + 1, np.int64)
    for d in range(n):
        for m in range(node_m0[d], node_m0[d + 1]):
            for g in range(mode_g0[m], mode_g0[m + 1]):
                if group_fail[g] > 0.0 and group_to[g] < 0:
                    continue  # it may abort
                owner[g] = d
                ok = True
                if group_fail[g] > 0.0 and kind[group_to[g]] == GOAL:
                    ok = False
                for o in range(group_o0[g], group_o0[g + 1]):
                    if out_p[o] > 0.0 and kind[out_to[o]] == GOAL:
                        ok = False
                if ok:
                    stays[g] = True
                    count[d] += 1
                    if group_fail[g] > 0.0:
                        users_0[group_to[g] + 1] += 1
                    for o in range(group_o0[g], group_o0[g + 1]):
                        if out_p[o] > 0.0:
                            users_0[out_to[o] + 1] += 1
    for d in range(n):
        users_0[d + 1] += users_0[d]
    users = np.empty(users_0[n], np.int64)
    fill = users_0[:-1].copy()
    for g in range(n_g):
        if stays[g]:
            if group_fail[g] > 0.0:
                users[fill[group_to[g]]] = g
                fill[group_to[g]] += 1
            for o in range(group_o0[g], group_o0[g + 1]):
                if out_p[o] > 0.0:
                    users[fill[out_to[o]]] = g
                    fill[out_to[o]] += 1
    removed = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    top = 0
    n_removed = 0
    for d in range(n):
        if count[d] == 0:
            removed[d] = True
            n_removed += 1
            stack[top] = d
            top += 1
    while top:
        top -= 1
        t = stack[top]
        for k in range(users_0[t], users_0[t + 1]):
            g = users[k]
            if stays[g]:
                stays[g] = False
                u = owner[g]
                count[u] -= 1
                if count[u] == 0 and not removed[u]:
                    removed[u] = True
                    n_removed += 1
                    stack[top] = u
                    top += 1
    return n_removed < n
