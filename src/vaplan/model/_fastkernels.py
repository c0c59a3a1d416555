"""Numba kernels of the fast JSON loader (:mod:`vaplan.model._fast`).

- :func:`parse_json_task`: a strict one-pass reader of plain ``vaplan/1`` JSON into flat arrays
  (anything it does not take -- escapes or non-ASCII in strings, unknown or repeated keys, wrong
  types, a manual mode written before the autonomous one -- makes it give up, and the caller falls back
  to the stdlib reader and the validator, which name the problem);
- :func:`resolve_ids`: id spans -> declaration index through an open-addressing hash table (FNV-1a),
  finding repeated ids;
- :func:`dfs_order`: the iterative depth-first search of the slow validator's cycle check and of
  :func:`vaplan.model._task._topological_order`, giving the same post-order (= the compiled
  evaluation order) or reporting a cycle;
- :func:`reachable_from`: the nodes reachable from start (for the unreachable-node warning);
- :func:`group_sums_ok`: the group-sum check of the validator.

The reader returns raw arrays in declaration order; :func:`vaplan.engine.compile_task` lays them out
for the engine (``vaplan.engine._kernels.compile_arrays``), so the model imports nothing of the engine.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

_JIT: dict[str, Any] = {"cache": True, "nogil": True, "boundscheck": False}

_FNV_OFFSET = np.uint64(14695981039346656037)
_FNV_PRIME = np.uint64(1099511628211)


@nb.njit(**_JIT)
def dfs_order(node_o0, out_to, order):
    """Fill ``order`` with the DFS post-order (roots in declaration order, successors in outcome
    order); return the number of nodes written, or ``-1 - t`` when a back edge reaches node ``t``."""
    n = node_o0.shape[0] - 1
    state = np.zeros(n, np.int8)
    stack = np.empty(n, np.int64)
    ptr = np.empty(n, np.int64)
    k = 0
    for root in range(n):
        if state[root] != 0:
            continue
        top = 0
        stack[0] = root
        ptr[0] = node_o0[root]
        state[root] = 1
        while top >= 0:
            v = stack[top]
            p = ptr[top]
            end = node_o0[v + 1]
            pushed = False
            while p < end:
                t = out_to[p]
                p += 1
                s = state[t]
                if s == 1:
                    return -1 - t
                if s == 0:
                    ptr[top] = p
                    state[t] = 1
                    top += 1
                    stack[top] = t
                    ptr[top] = node_o0[t]
                    pushed = True
                    break
            if not pushed:
                state[v] = 2
                order[k] = v
                k += 1
                top -= 1
    return k


@nb.njit(**_JIT)
def reachable_from(start, node_o0, out_to):
    """Boolean mask of the nodes reachable from ``start``."""
    n = node_o0.shape[0] - 1
    seen = np.zeros(n, np.bool_)
    stack = np.empty(n, np.int64)
    seen[start] = True
    stack[0] = start
    top = 1
    while top > 0:
        top -= 1
        v = stack[top]
        for p in range(node_o0[v], node_o0[v + 1]):
            t = out_to[p]
            if not seen[t]:
                seen[t] = True
                stack[top] = t
                top += 1
    return seen


@nb.njit(**_JIT)
def group_sums_ok(group_o0, out_p, tol):
    """Whether every group's probabilities, summed left to right, stay within ``1 + tol``."""
    for g in range(group_o0.shape[0] - 1):
        total = 0.0
        for o in range(group_o0[g], group_o0[g + 1]):
            total += out_p[o]
        if total > 1.0 + tol:
            return False
    return True


# -- the strict JSON reader ----------------------------------------------------------------------
#: status codes of :func:`parse_json_task`
PARSE_OK = 0
PARSE_GIVE_UP = 1
PARSE_MORE_ROOM = 2  # the deferred-number table is full: call again with a bigger one

_KEYS = ("format", "name", "units", "start", "subtasks", "nodes", "goal", "fixed", "subtask", "autonomous",
         "manual", "cost", "next", "failure_cost", "groups", "to", "p")
(K_FORMAT, K_NAME, K_UNITS, K_START, K_SUBTASKS, K_NODES, K_GOAL, K_FIXED, K_SUBTASK, K_AUTO, K_MAN,
 K_COST, K_NEXT, K_FC, K_GROUPS, K_TO, K_P) = range(len(_KEYS))
_KEY_BYTES = np.frombuffer("".join(_KEYS).encode(), np.uint8).copy()
_KEY_OFF = np.cumsum(np.array([0] + [len(k) for k in _KEYS], np.int64))
_POW10 = np.array([10.0 ** k for k in range(23)], np.float64)
_TWO53 = 1 << 53

#: deferred-number targets (numbers not read exactly here are converted by Python's float())
D_MODE_COST, D_MODE_FC, D_GROUP_FC, D_OUT_P, D_OUT_COST = range(5)


@nb.njit(**_JIT)
def _ws(buf, i):
    n = buf.shape[0]
    while i < n:
        c = buf[i]
        if c == 32 or c == 10 or c == 13 or c == 9:
            i += 1
        else:
            break
    return i


@nb.njit(**_JIT)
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


@nb.njit(**_JIT)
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


@nb.njit(**_JIT)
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


@nb.njit(**_JIT)
def _next(buf, i, close):
    """After a member: ``(1, next member)`` at a comma, ``(0, i)`` at ``close``, else ``(-1, i)``."""
    i = _ws(buf, i)
    if i < buf.shape[0]:
        if buf[i] == 44:
            return 1, _ws(buf, i + 1)
        if buf[i] == close:
            return 0, i
    return -1, i


@nb.njit(**_JIT)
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


@nb.njit(**_JIT)
def _value_number(buf, i, target, idx, arr, row, col, deferred, C):
    """Read a number into ``arr[row, col]`` (or defer it); the end position, -1 to give up, -2 if the
    deferred table is full."""
    end, v, exact = _number(buf, i)
    if end < 0:
        return -1
    if exact:
        arr[row, col] = v
    else:
        k = C[5]
        if k >= deferred.shape[0]:
            return -2
        deferred[k, 0] = target
        deferred[k, 1] = idx
        deferred[k, 2] = i
        deferred[k, 3] = end
        C[5] = k + 1
        arr[row, col] = 0.0
    return end


@nb.njit(**_JIT)
def _outcomes(buf, i, out_sp, out_f, deferred, C):
    """A list of outcomes at ``buf[i]``; ``(end, count)``."""
    n = buf.shape[0]
    if i >= n or buf[i] != 91:
        return -1, 0
    i = _ws(buf, i + 1)
    count = 0
    if i < n and buf[i] == 93:
        return i + 1, 0
    while True:
        if i >= n or buf[i] != 123:
            return -1, 0
        o = C[4]
        if o >= out_sp.shape[0]:
            return -1, 0
        out_sp[o, 0] = -1
        out_f[o, 0] = np.nan
        out_f[o, 1] = 0.0
        seen = 0
        i = _ws(buf, i + 1)
        if i < n and buf[i] == 125:
            return -1, 0
        while True:
            k, i = _key(buf, i)
            if k < 0 or (seen >> k) & 1:
                return -1, 0
            seen |= 1 << k
            if k == K_TO:
                e = _string_end(buf, i)
                if e < 0:
                    return -1, 0
                out_sp[o, 0] = i + 1
                out_sp[o, 1] = e
                i = e + 1
            elif k == K_P:
                i = _value_number(buf, i, D_OUT_P, o, out_f, o, 0, deferred, C)
            elif k == K_COST:
                i = _value_number(buf, i, D_OUT_COST, o, out_f, o, 1, deferred, C)
            else:
                return -1, 0
            if i < 0:
                return i, 0
            more, i = _next(buf, i, 125)
            if more > 0:
                continue
            if more == 0:
                break
            return -1, 0
        if not ((seen >> K_TO) & 1 and (seen >> K_P) & 1):
            return -1, 0
        C[4] = o + 1
        count += 1
        more, i = _next(buf, i + 1, 93)
        if more > 0:
            continue
        if more == 0:
            return i + 1, count
        return -1, 0


@nb.njit(**_JIT)
def _group(buf, i, grp_f, grp_i, out_sp, out_f, deferred, C):
    n = buf.shape[0]
    if i >= n or buf[i] != 123:
        return -1
    g = C[3]
    if g >= grp_f.shape[0]:
        return -1
    C[3] = g + 1
    grp_f[g, 0] = 0.0
    grp_i[g] = 0
    seen = 0
    i = _ws(buf, i + 1)
    if i < n and buf[i] == 125:
        return -1
    while True:
        k, i = _key(buf, i)
        if k < 0 or (seen >> k) & 1:
            return -1
        seen |= 1 << k
        if k == K_NEXT:
            i, cnt = _outcomes(buf, i, out_sp, out_f, deferred, C)
            grp_i[g] = cnt
        elif k == K_FC:
            i = _value_number(buf, i, D_GROUP_FC, g, grp_f, g, 0, deferred, C)
        else:
            return -1
        if i < 0:
            return i
        more, i = _next(buf, i, 125)
        if more > 0:
            continue
        if more == 0:
            break
        return -1
    if not (seen >> K_NEXT) & 1:
        return -1
    return i + 1


@nb.njit(**_JIT)
def _mode(buf, i, mode_f, mode_i, grp_f, grp_i, out_sp, out_f, deferred, C):
    """A mode object at ``buf[i]`` (index ``C[2]``); the end position or -1 / -2."""
    n = buf.shape[0]
    if i >= n or buf[i] != 123:
        return -1
    m = C[2]
    if m >= mode_f.shape[0]:
        return -1
    C[2] = m + 1
    mode_f[m, 0] = 0.0
    mode_f[m, 1] = np.nan
    mode_i[m, 0] = 0
    mode_i[m, 1] = 0
    seen = 0
    next_group = -1
    i = _ws(buf, i + 1)
    if i < n and buf[i] == 125:
        return -1
    while True:
        k, i = _key(buf, i)
        if k < 0 or (seen >> k) & 1:
            return -1
        seen |= 1 << k
        if k == K_COST:
            i = _value_number(buf, i, D_MODE_COST, m, mode_f, m, 0, deferred, C)
        elif k == K_FC:
            i = _value_number(buf, i, D_MODE_FC, m, mode_f, m, 1, deferred, C)
        elif k == K_NEXT:
            if (seen >> K_GROUPS) & 1:
                return -1
            g = C[3]
            if g >= grp_f.shape[0]:
                return -1
            C[3] = g + 1
            next_group = g
            i, cnt = _outcomes(buf, i, out_sp, out_f, deferred, C)
            grp_i[g] = cnt
            mode_i[m, 0] = 1
            mode_i[m, 1] = 1
        elif k == K_GROUPS:
            if (seen >> K_NEXT) & 1:
                return -1
            if i >= n or buf[i] != 91:
                return -1
            i = _ws(buf, i + 1)
            cnt = 0
            if i < n and buf[i] == 93:
                return -1  # empty groups
            while True:
                i = _group(buf, i, grp_f, grp_i, out_sp, out_f, deferred, C)
                if i < 0:
                    return i
                cnt += 1
                i = _ws(buf, i)
                if i < n and buf[i] == 44:
                    i = _ws(buf, i + 1)
                    continue
                if i < n and buf[i] == 93:
                    i += 1
                    break
                return -1
            mode_i[m, 0] = 2
            mode_i[m, 1] = cnt
        else:
            return -1
        if i < 0:
            return i
        more, i = _next(buf, i, 125)
        if more > 0:
            continue
        if more == 0:
            break
        return -1
    if mode_i[m, 0] == 0:
        return -1
    if mode_i[m, 0] == 2 and (seen >> K_FC) & 1:
        return -1
    if next_group >= 0:
        fc = mode_f[m, 1]
        grp_f[next_group, 0] = 0.0 if np.isnan(fc) else fc
        # a deferred mode failure cost is copied to its group by the caller (D_MODE_FC)
        mode_i[m, 1] = 1
    return i + 1


@nb.njit(**_JIT)
def parse_json_task(buf, top, sub_sp, node_sp, node_i, mode_f, mode_i, grp_f, grp_i, out_sp, out_f, deferred, C):
    """Read a plain ``vaplan/1`` JSON document into the given arrays (see module doc).

    ``top``: spans of format, name, units, start (``-1`` = absent; units ``-2`` = null);
    ``sub_sp[j]``: key span, description span (``-1`` = null); ``node_sp[d]``: id span;
    ``node_i[d]``: kind (0 goal, 1 fixed, 2 assignable), subtask span, number of modes, autonomous and
    manual mode index (or -1); modes ``mode_f`` (cost, failure cost or NaN) and ``mode_i`` (1 next /
    2 groups, number of groups); groups ``grp_f`` (failure cost), ``grp_i`` (number of outcomes);
    outcomes ``out_sp`` (target span) and ``out_f`` (p, cost). ``C``: counts of subtasks, nodes,
    modes, groups, outcomes, deferred numbers. Returns a PARSE_* status.
    """
    n = buf.shape[0]
    for t in range(8):
        top[t] = -1
    i = _ws(buf, 0)
    if i >= n or buf[i] != 123:
        return PARSE_GIVE_UP
    i = _ws(buf, i + 1)
    seen = 0
    if i < n and buf[i] == 125:
        return PARSE_GIVE_UP
    while True:
        k, i = _key(buf, i)
        if k < 0 or k > K_NODES or (seen >> k) & 1:
            return PARSE_GIVE_UP
        seen |= 1 << k
        if k == K_FORMAT or k == K_NAME or k == K_START or k == K_UNITS:
            slot = 0 if k == K_FORMAT else (1 if k == K_NAME else (2 if k == K_UNITS else 3))
            if k == K_UNITS and i + 4 <= n and buf[i] == 110 and buf[i + 1] == 117 and buf[i + 2] == 108 \
                    and buf[i + 3] == 108:
                top[2 * slot] = -2
                i += 4
            else:
                e = _string_end(buf, i)
                if e < 0:
                    return PARSE_GIVE_UP
                top[2 * slot] = i + 1
                top[2 * slot + 1] = e
                i = e + 1
        elif k == K_SUBTASKS:
            if i >= n or buf[i] != 123:
                return PARSE_GIVE_UP
            i = _ws(buf, i + 1)
            if not (i < n and buf[i] == 125):
                while True:
                    e = _string_end(buf, i)
                    if e < 0:
                        return PARSE_GIVE_UP
                    j = C[0]
                    if j >= sub_sp.shape[0]:
                        return PARSE_GIVE_UP
                    sub_sp[j, 0] = i + 1
                    sub_sp[j, 1] = e
                    i = _ws(buf, e + 1)
                    if i >= n or buf[i] != 58:
                        return PARSE_GIVE_UP
                    i = _ws(buf, i + 1)
                    if i + 4 <= n and buf[i] == 110 and buf[i + 1] == 117 and buf[i + 2] == 108 and buf[i + 3] == 108:
                        sub_sp[j, 2] = -1
                        sub_sp[j, 3] = -1
                        i += 4
                    else:
                        e = _string_end(buf, i)
                        if e < 0:
                            return PARSE_GIVE_UP
                        sub_sp[j, 2] = i + 1
                        sub_sp[j, 3] = e
                        i = e + 1
                    C[0] = j + 1
                    more, i = _next(buf, i, 125)
                    if more > 0:
                        continue
                    if more == 0:
                        break
                    return PARSE_GIVE_UP
            i += 1
        else:  # nodes
            if i >= n or buf[i] != 123:
                return PARSE_GIVE_UP
            i = _ws(buf, i + 1)
            if i < n and buf[i] == 125:
                return PARSE_GIVE_UP  # no nodes
            while True:
                e = _string_end(buf, i)
                if e < 0:
                    return PARSE_GIVE_UP
                d = C[1]
                if d >= node_sp.shape[0]:
                    return PARSE_GIVE_UP
                node_sp[d, 0] = i + 1
                node_sp[d, 1] = e
                i = _ws(buf, e + 1)
                if i >= n or buf[i] != 58:
                    return PARSE_GIVE_UP
                i = _ws(buf, i + 1)
                if i >= n or buf[i] != 123:
                    return PARSE_GIVE_UP
                i = _ws(buf, i + 1)
                nseen = 0
                node_i[d, 1] = -1
                node_i[d, 2] = -1
                node_i[d, 3] = 0
                node_i[d, 4] = -1
                node_i[d, 5] = -1
                if i < n and buf[i] == 125:
                    return PARSE_GIVE_UP
                while True:
                    nk, i = _key(buf, i)
                    if nk < K_GOAL or nk > K_MAN or (nseen >> nk) & 1:
                        return PARSE_GIVE_UP
                    nseen |= 1 << nk
                    if nk == K_GOAL:
                        if not (i + 4 <= n and buf[i] == 116 and buf[i + 1] == 114 and buf[i + 2] == 117
                                and buf[i + 3] == 101):
                            return PARSE_GIVE_UP  # only `true`
                        i += 4
                    elif nk == K_SUBTASK:
                        e = _string_end(buf, i)
                        if e < 0:
                            return PARSE_GIVE_UP
                        node_i[d, 1] = i + 1
                        node_i[d, 2] = e
                        i = e + 1
                    else:
                        if nk == K_AUTO and (nseen >> K_MAN) & 1:
                            return PARSE_GIVE_UP  # manual written first: the slow path keeps the order
                        mi = C[2]
                        i = _mode(buf, i, mode_f, mode_i, grp_f, grp_i, out_sp, out_f, deferred, C)
                        if i == -2:
                            return PARSE_MORE_ROOM
                        if i < 0:
                            return PARSE_GIVE_UP
                        node_i[d, 3] += 1
                        if nk == K_AUTO:
                            node_i[d, 4] = mi
                        elif nk == K_MAN:
                            node_i[d, 5] = mi
                    if i < 0:
                        return PARSE_GIVE_UP
                    more, i = _next(buf, i, 125)
                    if more > 0:
                        continue
                    if more == 0:
                        break
                    return PARSE_GIVE_UP
                goal = (nseen >> K_GOAL) & 1
                fixed = (nseen >> K_FIXED) & 1
                if goal:
                    if nseen != (1 << K_GOAL):
                        return PARSE_GIVE_UP
                    node_i[d, 0] = 0
                elif fixed:
                    if nseen != (1 << K_FIXED):
                        return PARSE_GIVE_UP
                    node_i[d, 0] = 1
                else:
                    if not (nseen >> K_SUBTASK) & 1 or node_i[d, 3] == 0:
                        return PARSE_GIVE_UP
                    node_i[d, 0] = 2
                C[1] = d + 1
                more, i = _next(buf, i + 1, 125)
                if more > 0:
                    continue
                if more == 0:
                    break
                return PARSE_GIVE_UP
            i += 1
        more, i = _next(buf, i, 125)
        if more > 0:
            continue
        if more == 0:
            break
        return PARSE_GIVE_UP
    if _ws(buf, i + 1) != n:
        return PARSE_GIVE_UP  # trailing data
    for req in (K_NAME, K_START, K_SUBTASKS, K_NODES):
        if not (seen >> req) & 1:
            return PARSE_GIVE_UP
    return PARSE_OK


@nb.njit(**_JIT)
def _span_hash(buf, s, e):
    h = _FNV_OFFSET
    for t in range(s, e):
        h = (h ^ np.uint64(buf[t])) * _FNV_PRIME
    return h


@nb.njit(**_JIT)
def _span_eq(buf, a0, a1, b0, b1):
    if a1 - a0 != b1 - b0:
        return False
    for t in range(a1 - a0):
        if buf[a0 + t] != buf[b0 + t]:
            return False
    return True


@nb.njit(**_JIT)
def resolve_ids(buf, key_sp, q_s, q_e, out):
    """Index the ids ``key_sp[:, 0:2]`` (byte spans) and look up the query spans ``q_s, q_e`` into
    ``out`` (-1 when unknown or the span is -1). Returns False if an id repeats."""
    nk = key_sp.shape[0]
    size = 1
    while size < 2 * nk + 2:
        size *= 2
    mask = np.uint64(size - 1)
    table = np.full(size, -1, np.int64)
    for k in range(nk):
        s, e = key_sp[k, 0], key_sp[k, 1]
        slot = _span_hash(buf, s, e) & mask
        while True:
            t = table[slot]
            if t < 0:
                table[slot] = k
                break
            if _span_eq(buf, s, e, key_sp[t, 0], key_sp[t, 1]):
                return False
            slot = (slot + np.uint64(1)) & mask
    for q in range(q_s.shape[0]):
        s, e = q_s[q], q_e[q]
        out[q] = -1
        if s < 0:
            continue
        slot = _span_hash(buf, s, e) & mask
        while True:
            t = table[slot]
            if t < 0:
                break
            if _span_eq(buf, s, e, key_sp[t, 0], key_sp[t, 1]):
                out[q] = t
                break
            slot = (slot + np.uint64(1)) & mask
    return True
