"""The trial-event schema and its vectorised validator (thesis sections 5.2 and 6.2: what is logged).

One event is one module execution. Columns (CSV names are exactly these)::

    trial_id operator condition trial_index node subtask mode start end result next_node
    level plan features

``level``, ``plan`` and ``features`` are optional. ``mode`` is ``autonomous``, ``manual``, ``fixed``,
``recovery`` (a *recovery row*: the time spent recovering from the fault just before it) or ``hold`` (a
*hold row*: time the robot was held, which is no module's time; see docs/trials.md); ``result`` is
``success``, ``retry`` or ``fault``. Text is kept exactly as written,
except that ASCII blanks (spaces, tabs) around names and numbers (``node``, ``subtask``, ``mode``,
``result``, ``next_node``, the numeric columns) are dropped; ``trial_id``, ``operator`` and
``condition`` are free text and kept whole (``" lead"`` stays ``" lead"``).

Validation works on whole columns (pyarrow/numpy), so a million rows validate in about a second.
Each rejected row keeps its row number (data rows counted from 1) and the first reason found.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from vaplan._checks import check_int, did_you_mean, reject, short
from vaplan.errors import require
from vaplan.model import (
    HOLD,
    NOT_EXECUTIONS,
    RECOVERY,
    ROW_COLUMNS,
    ROW_MODES,
    ROW_OPTIONAL,
    ROW_REQUIRED,
)

__all__ = [
    "COLUMNS",
    "REQUIRED",
    "OPTIONAL",
    "MODES",
    "RESULTS",
    "RECOVERY",
    "HOLD",
    "NOT_EXECUTIONS",
    "Event",
    "Reject",
    "arrow_schema",
    "normalize",
    "parse_time",
]

#: The columns (:data:`vaplan.model.ROW_REQUIRED`, :data:`~vaplan.model.ROW_OPTIONAL` and
#: :data:`~vaplan.model.ROW_COLUMNS`, which the model owns: the runtime writes them too).
REQUIRED: tuple[str, ...] = ROW_REQUIRED
OPTIONAL: tuple[str, ...] = ROW_OPTIONAL
COLUMNS: tuple[str, ...] = ROW_COLUMNS

#: The modes a row may have (:data:`vaplan.model.ROW_MODES`, which owns them with
#: :data:`~vaplan.model.RECOVERY`, :data:`~vaplan.model.HOLD` and :data:`~vaplan.model.NOT_EXECUTIONS`).
MODES: tuple[str, ...] = ROW_MODES
RESULTS: tuple[str, ...] = ("success", "retry", "fault")

#: Columns that must be non-empty on every row (``next_node`` too, on a ``success``).
NON_EMPTY: tuple[str, ...] = ("trial_id", "trial_index", "node", "mode", "start", "end", "result")


@dataclass(frozen=True, slots=True, kw_only=True)
class Event:
    """One module execution (one row of a trial log).

    Times are seconds (any epoch; ISO-8601 text is converted to seconds since 1970 UTC on import).
    ``features`` is a JSON object (a mapping here, text in the store).

    Attributes
    ----------
    trial_id : str
        The trial the execution belongs to.
    node : str
        The node executed.
    mode : str
        ``autonomous``, ``manual``, ``fixed``, ``recovery`` or ``hold``.
    start, end : float
        Start and end time (seconds).
    result : str
        ``success``, ``fault`` or ``retry``.
    operator : str
        The operator's id (empty: no operator involved).
    condition : str
        The experimental condition.
    trial_index : int
        The operator's trial number (1-based).
    subtask : str
        The node's subtask.
    next_node : str
        The successor reached on success.
    level : int or None
        The trial's autonomy level.
    plan : str
        The trial's autonomous subtasks, comma-separated.
    features : Mapping or None
        Extra measurements as a JSON object.
    """

    trial_id: str
    node: str
    mode: str
    start: float
    end: float
    result: str
    operator: str = ""
    condition: str = ""
    trial_index: int = 1
    subtask: str = ""
    next_node: str = ""
    level: int | None = None
    plan: str = ""
    features: Mapping[str, Any] | None = field(default=None, compare=False)

    @property
    def duration(self) -> float:
        return self.end - self.start

    def to_row(self) -> dict[str, Any]:
        """The event as a row mapping (``features`` as JSON text)."""
        d = {c: getattr(self, c) for c in COLUMNS}
        if self.features is not None:
            d["features"] = json.dumps(dict(self.features), sort_keys=True)
        return d


@dataclass(frozen=True, slots=True)
class Reject:
    """A row refused on import: where it was and why.

    Attributes
    ----------
    file : str
        The file the row came from.
    row : int
        Its row number.
    reason : str
        Why it was refused.
    raw : str
        The row's original text, when known.
    """

    file: str
    row: int
    reason: str
    raw: str = ""


def arrow_schema():
    """The pyarrow schema of a validated event table (what ``TrialStore.events`` returns)."""
    pa = require("pyarrow", "data")
    return pa.schema([
        ("trial_id", pa.string()), ("operator", pa.string()), ("condition", pa.string()),
        ("trial_index", pa.int64()), ("node", pa.string()), ("subtask", pa.string()),
        ("mode", pa.string()), ("start", pa.float64()), ("end", pa.float64()),
        ("result", pa.string()), ("next_node", pa.string()), ("level", pa.int64()),
        ("plan", pa.string()), ("features", pa.string()),
    ])


def parse_time(text: str) -> float:
    """Seconds from a number or an ISO-8601 timestamp (naive times are taken as UTC)."""
    try:
        v = float(text)
    except ValueError:
        s = text.strip()
        if s.endswith(("Z", "z")):
            s = s[:-1] + "+00:00"
        dt = datetime.fromisoformat(s)  # raises ValueError on bad text
        if dt.tzinfo is None:
            dt = dt.replace(tzinfo=UTC)
        return dt.timestamp()
    if not math.isfinite(v):
        raise ValueError("not finite")
    return v


_NUMERIC = frozenset({"trial_index", "start", "end", "level"})
#: The largest integer a store column holds (SQLite INTEGER, PostgreSQL BIGINT, Arrow int64).
INT64_MAX = 2**63 - 1


def check_int64(value: Any, *, name: str, place: str | None = None) -> int:
    """``value`` (an int or decimal text) as an integer within the 64-bit range, else one-line
    :class:`~vaplan.errors.InputError` naming ``name``."""
    from vaplan.errors import InputError

    if isinstance(value, int):  # a bool is refused with check_int's message
        v = check_int(value, name, place=place)
    else:
        text = str(value).strip()
        digits = text.lstrip("+-").lstrip("0")
        if not text.lstrip("+-").isdigit() or len(digits) > 19:
            if text.lstrip("+-").isdigit():
                raise InputError(f"{name}: {short(text)} is past the 64-bit integer range", place=place)
            reject(text, name, "an integer", place=place)
        v = int(text)
    if not -INT64_MAX - 1 <= v <= INT64_MAX:
        raise InputError(f"{name}: {short(v)} is past the 64-bit integer range", place=place)
    return v
_NUM_RE = r"^\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*$"
_INT_RE = r"^\s*\+?\d+\s*$"


class _Reasons:
    """First-failure bookkeeping over n rows."""

    def __init__(self, n: int):
        self.bad = np.zeros(n, dtype=bool)
        self.why: dict[int, str] = {}

    def flag(self, mask: np.ndarray, message) -> None:
        """Flag rows in ``mask`` not already flagged; ``message(i)`` or a fixed string."""
        new = mask & ~self.bad
        if not new.any():
            return
        idx = np.flatnonzero(new)
        self.bad |= new
        if callable(message):
            for i in idx:
                self.why[int(i)] = message(int(i))
        else:
            for i in idx:
                self.why[int(i)] = message


#: What the reader trims around names and numbers: ASCII blanks only (free text -- trial_id, operator,
#: condition -- is kept exactly as written; other white space and control characters are data).
_BLANKS = " \t"


def _trim(pc, arr):
    """``arr`` without leading and trailing :data:`_BLANKS`."""
    return pc.utf8_trim(arr, characters=_BLANKS)


def _strings(pa, pc, arr, *, numeric: bool = False) -> tuple[np.ndarray | None, Any]:
    """(is_empty mask, string array with nulls as "") for a column; numbers and timestamps are not
    cast to text (their readers use them as they are): their mask is the nulls, the text None."""
    if arr is None:
        return None, None
    t = arr.type
    if numeric and (pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_timestamp(t)):
        return np.asarray(arr.is_null()), None
    s = arr if pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type) else pc.cast(arr, pa.string())
    s = pc.fill_null(s, "")
    empty = np.asarray(pc.equal(pc.utf8_length(_trim(pc, s)), 0))
    return empty, s


def normalize(
    columns: Mapping[str, Any],
    *,
    rows: np.ndarray | None = None,
    task=None,
    source: str = "<events>",
    type_errors: Mapping[int, str] | None = None,
    raw_text=None,
):
    """Validate raw event columns into a typed event table.

    Parameters
    ----------
    columns
        Column name -> pyarrow array (string, or numeric for ``trial_index``/``start``/``end``/
        ``level``). Missing optional columns may be absent; a missing required column rejects every
        row.
    rows
        Row number of each entry (default 1..n), as reported in rejects.
    task
        The skeleton (:class:`vaplan.model.Task`); when given, nodes, subtasks, modes, successors and
        plan subtasks are checked against it.
    source
        The file name the rejects are reported under.
    type_errors
        Row index -> reason, for rows the reader already knows are malformed (bad JSON, wrong types).
    raw_text
        Optional callable ``i -> str`` giving the row's original text for the rejects table.

    Returns
    -------
    (pyarrow.Table, list[Reject])
        The valid rows (schema :func:`arrow_schema`, input order) and the rejected ones.
    """
    pa = require("pyarrow", "data")
    pc = require("pyarrow.compute", "data")
    raw = _read_columns(pa, pc, columns, type_errors)
    if rows is None:
        rows = np.arange(1, raw.n + 1, dtype=np.int64)
    res = _check_presence(raw)
    mode_np = _check_categories(raw, res)
    trial_index = _integers(raw, "trial_index")
    start = _seconds(raw, "start")
    end = _seconds(raw, "end")
    raw.R.flag((end < start) & ~raw.E["start"] & ~raw.E["end"], lambda i: f"end < start ({end[i]:g} < {start[i]:g})")
    level = _integers(raw, "level")
    _check_features(raw)
    if task is not None:
        _check_task(raw, task, mode_np)
    table = _valid_rows(raw, res, trial_index, start, end, level)
    rejects = [
        Reject(source, int(rows[i]), raw.R.why[i], raw_text(i) if raw_text is not None else "")
        for i in sorted(raw.R.why)
    ]
    return table, rejects


@dataclass(frozen=True)
class _Raw:
    """Event columns under validation: the input arrays, each column's text (``S``, nulls as "")
    and is-empty mask (``E``), the row count and the first reason found per row (``R``)."""

    pa: Any
    pc: Any
    columns: Mapping[str, Any]
    S: dict[str, Any]
    E: dict[str, Any]
    n: int
    R: _Reasons


def _read_columns(pa, pc, columns: Mapping[str, Any], type_errors: Mapping[int, str] | None) -> _Raw:
    """The columns as text and is-empty masks (a missing column: all empty), the reader's type
    errors and the missing required columns recorded as reasons."""
    n = None
    for v in columns.values():
        n = len(v)
        break
    n = n or 0
    R = _Reasons(n)
    if type_errors:
        for i, why in type_errors.items():
            if not R.bad[i]:
                R.bad[i] = True
                R.why[i] = why
    for c in REQUIRED:
        if c not in columns:
            R.flag(np.ones(n, dtype=bool), f"missing field '{c}' (no such column)")
    S: dict[str, Any] = {}
    E: dict[str, Any] = {}  # the is-empty masks (None for a column given as None)
    for c in COLUMNS:
        if c in columns:
            E[c], S[c] = _strings(pa, pc, columns[c], numeric=c in _NUMERIC)
        else:
            E[c], S[c] = np.ones(n, dtype=bool), pa.array([""] * n, pa.string()) if n else pa.array([], pa.string())
    return _Raw(pa, pc, columns, S, E, n, R)


def _check_presence(raw: _Raw):
    """Rows missing a field they need (``next_node`` on a success), and hold rows that are not
    successes; returns the trimmed ``result`` column."""
    pa, pc, S, E, R = raw.pa, raw.pc, raw.S, raw.E, raw.R
    for c in NON_EMPTY:
        if c in raw.columns:
            R.flag(E[c], f"missing field '{c}'")
    res = _trim(pc, S["result"])
    is_success = np.asarray(pc.equal(res, "success"))
    is_rec = np.asarray(pc.is_in(_trim(pc, S["mode"]), value_set=pa.array(NOT_EXECUTIONS)))
    R.flag(is_success & ~is_rec & E["next_node"], "missing field 'next_node' (required on a success)")
    is_hold = np.asarray(pc.equal(_trim(pc, S["mode"]), HOLD))
    R.flag(is_hold & ~is_success & ~E["result"], "a hold row's result is success")
    return res


def _check_categories(raw: _Raw, res) -> np.ndarray:
    """Rows whose ``mode`` or ``result`` is not one of the schema's; returns the trimmed modes."""
    pa, pc, R = raw.pa, raw.pc, raw.R
    mode_np = _trim(pc, raw.S["mode"]).to_numpy(zero_copy_only=False)
    res_np = res.to_numpy(zero_copy_only=False)
    bad_mode = ~np.asarray(pc.is_in(_trim(pc, raw.S["mode"]), value_set=pa.array(MODES)))
    R.flag(bad_mode, lambda i: f"unknown mode {mode_np[i]!r} (autonomous, manual, fixed, recovery or hold)"
                               f"{_nearest(mode_np[i], MODES)}")
    bad_res = ~np.asarray(pc.is_in(res, value_set=pa.array(RESULTS)))
    R.flag(bad_res, lambda i: f"unknown result {res_np[i]!r} (success, retry or fault){_nearest(res_np[i], RESULTS)}")
    return mode_np


def _integers(raw: _Raw, c: str) -> np.ndarray:
    """Column ``c`` as non-negative 64-bit integers (0 where empty or rejected)."""
    pa, pc, E, R, n = raw.pa, raw.pc, raw.E, raw.R, raw.n
    arr = raw.columns.get(c)
    out = np.zeros(n, dtype=np.int64)
    if arr is None:
        return out
    if pa.types.is_integer(arr.type):
        if pa.types.is_unsigned_integer(arr.type) and arr.type.bit_width == 64:
            big = np.asarray(pc.fill_null(pc.greater(arr, pa.scalar(INT64_MAX, pa.uint64())), False))
            R.flag(big & ~E[c], lambda i: f"{c}: {arr[i].as_py()} is past the 64-bit integer range")
            arr = pc.if_else(pa.array(big), pa.scalar(0, arr.type), arr)
        vals = np.asarray(pc.fill_null(arr, 0).cast(pa.int64()))
        R.flag((vals < 0) & ~E[c], lambda i: f"{c}: must be a non-negative integer, got {vals[i]}")
        return vals
    s = _trim(pc, raw.S[c])
    ok = np.asarray(pc.match_substring_regex(s, _INT_RE))
    txt = s.to_numpy(zero_copy_only=False)
    R.flag(~ok & ~E[c], lambda i: f"{c}: must be a non-negative integer, got {short(txt[i])}")
    # what the pattern allows around the digits (a sign, any white space) is not what the cast reads
    plain = pc.utf8_ltrim(pc.utf8_trim_whitespace(s), "+")
    digits = pc.utf8_ltrim(plain, "0")
    n_dig = np.asarray(pc.utf8_length(digits))
    big = ok & ((n_dig > 19) | ((n_dig == 19) & np.asarray(pc.greater(digits, str(INT64_MAX)))))
    R.flag(big, lambda i: f"{c}: {short(txt[i])} is past the 64-bit integer range")
    ok = ok & ~big
    if ok.any():
        out = np.asarray(pc.cast(pc.if_else(pa.array(ok), plain, "0"), pa.int64()))
    return out


def _seconds(raw: _Raw, c: str) -> np.ndarray:
    """Column ``c`` as finite seconds: numbers, timestamps, or text that is a number or an ISO-8601
    time (:func:`parse_time`)."""
    pa, pc, R, n = raw.pa, raw.pc, raw.R, raw.n
    arr = raw.columns.get(c)
    if arr is None:
        return np.zeros(n)
    if pa.types.is_integer(arr.type) or pa.types.is_floating(arr.type):
        vals = np.asarray(pc.fill_null(pc.cast(arr, pa.float64()), 0.0))
        R.flag(~np.isfinite(vals), f"{c}: must be a finite number")
        return vals
    if pa.types.is_timestamp(arr.type):
        vals = np.asarray(pc.cast(pc.cast(arr, pa.timestamp("us", tz="UTC")), pa.int64()).fill_null(0)) / 1e6
        return vals.astype(np.float64)
    s = _trim(pc, raw.S[c])
    isnum = np.asarray(pc.match_substring_regex(s, _NUM_RE))
    out = np.zeros(n)
    if isnum.any():
        out = np.array(pc.cast(pc.if_else(pa.array(isnum), s, "0"), pa.float64()))  # writable copy
    other = np.flatnonzero(~isnum & ~raw.E[c])
    if len(other):
        txt = s.to_numpy(zero_copy_only=False)
        badmask = np.zeros(n, dtype=bool)
        for i in other:
            try:
                out[i] = parse_time(txt[i])
            except (ValueError, OverflowError):
                badmask[i] = True
        R.flag(badmask, lambda i: f"{c}: not a number of seconds or an ISO-8601 time: {txt[i]!r}")
    R.flag(~np.isfinite(out), f"{c}: must be a finite number")
    return out


def _check_features(raw: _Raw) -> None:
    """Rows whose ``features`` is not a JSON object."""
    has_feat = ~raw.E["features"]
    if not has_feat.any():
        return
    ftxt = raw.S["features"].to_numpy(zero_copy_only=False)
    badf = np.zeros(raw.n, dtype=bool)
    feat_why: dict[int, str] = {}
    for j in np.flatnonzero(has_feat).tolist():
        try:
            obj = json.loads(ftxt[j])
        except (ValueError, RecursionError) as exc:
            badf[j] = True
            feat_why[j] = f"features: bad JSON ({exc.__class__.__name__}: {str(exc).splitlines()[0]})"
            continue
        if not isinstance(obj, dict):
            badf[j] = True
            feat_why[j] = f"features: must be a JSON object, got {type(obj).__name__}"
    raw.R.flag(badf, lambda i: feat_why[i])


def _valid_rows(raw: _Raw, res, trial_index: np.ndarray, start: np.ndarray, end: np.ndarray, level: np.ndarray):
    """The rows no reason rejected, typed (schema :func:`arrow_schema`, input order)."""
    pa, pc, S, E = raw.pa, raw.pc, raw.S, raw.E
    keep = ~raw.R.bad
    keep_arr = pa.array(keep)

    def take(a):
        return a.filter(keep_arr)

    has_feat = ~E["features"]
    return pa.table(
        {
            "trial_id": take(S["trial_id"]),
            "operator": take(S["operator"]),
            "condition": take(S["condition"]),
            "trial_index": pa.array(trial_index[keep], pa.int64()),
            "node": take(_trim(pc, S["node"])),
            "subtask": take(_trim(pc, S["subtask"])),
            "mode": take(_trim(pc, S["mode"])),
            "start": pa.array(start[keep], pa.float64()),
            "end": pa.array(end[keep], pa.float64()),
            "result": take(_trim(pc, res)),
            "next_node": take(_trim(pc, S["next_node"])),
            "level": pa.array(level[keep], pa.int64(), mask=E["level"][keep]),
            "plan": take(S["plan"]),
            "features": pc.if_else(pa.array(E["features"][keep]), pa.scalar(None, pa.string()), take(S["features"]))
            if has_feat.any()
            else pa.nulls(int(keep.sum()), pa.string()),
        },
        schema=arrow_schema(),
    )


def _nearest(name: str, choices) -> str:
    """``; did you mean 'x'?`` for the closest of ``choices`` (as task files suggest), else ``""``."""
    return did_you_mean(str(name), choices)


def _check_task(raw: _Raw, task, mode_np: np.ndarray) -> None:
    """Node, subtask, mode, successor and plan checks against the skeleton."""
    node_ids = list(task.nodes)
    node_txt = _trim(raw.pc, raw.S["node"])
    ni = np.asarray(raw.pc.fill_null(raw.pc.index_in(node_txt, value_set=raw.pa.array(node_ids, raw.pa.string())), -1))
    node_np = node_txt.to_numpy(zero_copy_only=False)
    goal = np.array([task.nodes[k].is_goal for k in node_ids] + [False])
    raw.R.flag((ni < 0) & ~raw.E["node"], lambda i: f"unknown node {node_np[i]!r}{_nearest(node_np[i], node_ids)}")
    raw.R.flag(goal[ni], lambda i: f"node {node_np[i]!r} is a goal (goals are not executed)")
    _check_subtasks(raw, task, ni, node_np)
    mcode = _check_modes(raw, task, ni, node_np, mode_np)
    _check_successors(raw, task, ni, node_np, mode_np, mcode)
    _check_plans(raw, task)


def _check_subtasks(raw: _Raw, task, ni: np.ndarray, node_np: np.ndarray) -> None:
    """A row's subtask is its node's label (empty for fixed steps)."""
    node_ids = list(task.nodes)
    expect = np.array([task.nodes[k].subtask or "" for k in node_ids] + [""], dtype=object)
    sub_np = _trim(raw.pc, raw.S["subtask"]).to_numpy(zero_copy_only=False).astype(object)
    known_sub = set(task.subtasks)
    sub_bad = (sub_np != expect[ni]) & (ni >= 0)
    raw.R.flag(
        sub_bad,
        lambda i: (
            f"unknown subtask {sub_np[i]!r}{_nearest(sub_np[i], task.subtasks)}" if sub_np[i] and sub_np[i] not in known_sub
            else f"subtask {sub_np[i]!r} does not match node {node_np[i]!r} (subtask {expect[ni[i]] or '(none)'!r})"
        ),
    )


def _check_modes(raw: _Raw, task, ni: np.ndarray, node_np: np.ndarray, mode_np: np.ndarray) -> np.ndarray:
    """A row's mode is one its node offers (recovery and hold rows are allowed at any non-goal
    node); returns the mode codes (index in :data:`MODES`)."""
    nidx = {k: i for i, k in enumerate(task.nodes)}
    mcode = np.asarray(raw.pc.fill_null(raw.pc.index_in(_trim(raw.pc, raw.S["mode"]), value_set=raw.pa.array(MODES)), 0))
    offered = np.zeros((len(nidx) + 1, len(MODES)), dtype=bool)
    for k, nd in task.nodes.items():
        for m in nd.modes:
            offered[nidx[k], MODES.index(m)] = True
        if not nd.is_goal:
            for m in NOT_EXECUTIONS:
                offered[nidx[k], MODES.index(m)] = True
    raw.R.flag(
        ~offered[ni, mcode] & (ni >= 0),
        lambda i: f"node {node_np[i]!r} has no {mode_np[i]} mode (offers {', '.join(task.nodes[node_np[i]].modes)})",
    )
    return mcode


def _check_successors(raw: _Raw, task, ni: np.ndarray, node_np: np.ndarray, mode_np: np.ndarray,
                      mcode: np.ndarray) -> None:
    """A row's next_node is a successor of its node's mode; recovery and hold rows have none."""
    pa, pc, R = raw.pa, raw.pc, raw.R
    node_ids = list(task.nodes)
    nidx = {k: i for i, k in enumerate(node_ids)}
    nxt = _trim(pc, raw.S["next_node"])
    xi = np.asarray(pc.fill_null(pc.index_in(nxt, value_set=pa.array(node_ids, pa.string())), -1))
    nxt_np = nxt.to_numpy(zero_copy_only=False)
    allowed = np.zeros((len(node_ids) + 1, len(MODES), len(node_ids) + 1), dtype=bool)
    for k, nd in task.nodes.items():
        for m, md in nd.modes.items():
            for t in md.targets():
                allowed[nidx[k], MODES.index(m), nidx[t]] = True
    has_next = ~raw.E["next_node"]
    R.flag(has_next & (xi < 0), lambda i: f"unknown next_node {nxt_np[i]!r}{_nearest(nxt_np[i], node_ids)}")
    R.flag(
        has_next & np.isin(mcode, [MODES.index(m) for m in NOT_EXECUTIONS]),
        lambda i: f"a {mode_np[i]} row has no next_node",
    )
    R.flag(
        has_next & ~allowed[ni, mcode, xi],
        lambda i: f"next_node {nxt_np[i]!r} is not a successor of {node_np[i]!r} ({mode_np[i]}) in the skeleton",
    )


def _check_plans(raw: _Raw, task) -> None:
    """A row's plan is comma-separated subtask ids of the skeleton."""
    plan_np = raw.S["plan"].to_numpy(zero_copy_only=False)
    has_plan = ~raw.E["plan"]
    if has_plan.any():
        known_sub = set(task.subtasks)
        uniq, inv = np.unique(plan_np[has_plan].astype(str), return_inverse=True)
        bad_u = np.array([any(p.strip() not in known_sub for p in u.split(",") if p.strip()) for u in uniq])
        mask = np.zeros(raw.n, dtype=bool)
        mask[np.flatnonzero(has_plan)] = bad_u[inv]
        raw.R.flag(mask, lambda i: f"plan {plan_np[i]!r} names a subtask the skeleton does not have")
