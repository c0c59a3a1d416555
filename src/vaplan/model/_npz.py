"""The binary task format ``.vaplan.npz``: a task's arrays in a NumPy zip archive, for big tasks.

A ``vaplan/1`` task written as the flat arrays of :class:`vaplan.model._arrays.TaskArrays`, each an
uncompressed ``.npy`` member of one zip file (``numpy.savez``), so that loading is a read of the
arrays, checks on them and no parsing (a 1,000,000-node task loads about as fast as the disk reads
it). The members (:data:`MEMBERS`; all one-dimensional, little-endian):

- ``meta``: UTF-8 JSON ``{"format": "vaplan/1", "layout": "vaplan.npz/1", "name", "units", "start"}``
  (``start``: the start node's declaration index);
- ``node_ids`` / ``subtask_ids`` / ``subtask_text``: the UTF-8 bytes of the node ids, subtask ids and
  subtask descriptions one after the other, each with its ``*_end`` offsets (int64, one per string);
- ``node_kind`` (int8: 0 goal, 1 fixed, 2 assignable), ``node_subtask`` (subtask index, -1),
  ``node_modes`` (node ``d``'s modes are ``node_modes[d]:node_modes[d+1]``), ``node_autonomous`` /
  ``node_manual`` (its autonomous / manual mode, -1);
- ``mode_cost``, ``mode_grouped`` (bool: written with ``groups``), ``mode_groups`` (offsets);
- ``group_failure_cost``, ``group_failure_to`` (node, -1: failure ends the task), ``group_outcomes``
  (offsets);
- ``outcome_to``, ``outcome_p``, ``outcome_cost``.

Every order is declaration order, as in the text formats, so a task read back equals the task
written. Annotations (``n``, ``p_ci``, ``x-...``) have no place in it: a task that has some is
refused (write it as JSON or YAML). The reader trusts nothing: each member's name, storage, dtype
and shape, every offset and index and every number is checked (the validator's rules and
messages), a member whose header claims more than the member holds is refused before anything is
allocated, and nothing is ever unpickled; any problem is one :class:`~vaplan.errors.TaskFormatError`
line naming the file and the member (or the task's key path).
"""

from __future__ import annotations

import io
import json
import os
import struct
import zipfile
import zlib
from typing import Any, NoReturn

import numpy as np

from vaplan.errors import TaskFormatError
from vaplan.model._arrays import (
    ASSIGNABLE,
    GOAL,
    TaskArrays,
    _group_place,
    _mode_place,
    _outcome_place,
    arrays_of,
    build_task,
    check_values,
)
from vaplan.model._task import Task

__all__ = ["LAYOUT", "MEMBERS", "SUFFIX", "read_npz", "write_npz", "task_arrays"]

#: The file name ending of the binary format (``load_task`` and ``write_task`` choose by it).
SUFFIX = ".npz"
#: The layout version written in ``meta``.
LAYOUT = "vaplan.npz/1"

_I8, _F8, _U1, _B1, _S1 = np.dtype("<i8"), np.dtype("<f8"), np.dtype("u1"), np.dtype("?"), np.dtype("i1")

#: member name -> dtype
MEMBERS: dict[str, np.dtype] = {
    "meta": _U1,
    "node_ids": _U1, "node_ids_end": _I8,
    "subtask_ids": _U1, "subtask_ids_end": _I8,
    "subtask_text": _U1, "subtask_text_end": _I8,
    "node_kind": _S1, "node_subtask": _I8, "node_modes": _I8, "node_autonomous": _I8, "node_manual": _I8,
    "mode_cost": _F8, "mode_grouped": _B1, "mode_groups": _I8,
    "group_failure_cost": _F8, "group_failure_to": _I8, "group_outcomes": _I8,
    "outcome_to": _I8, "outcome_p": _F8, "outcome_cost": _F8,
}


# -- writing ----------------------------------------------------------------------------------------
def task_arrays(task: Task) -> TaskArrays:
    """The arrays of ``task`` (:func:`vaplan.model._arrays.arrays_of`) for this format.

    Raises
    ------
    vaplan.errors.TaskFormatError
        When the task carries annotations (the binary format has no place for them).
    """
    a = arrays_of(task)
    if task.annotations:
        _refuse(task, next(iter(task.annotations)))
    if a.notes:
        kind, i = next(iter(a.notes))  # the first annotated object in declaration order
        places = {"node": lambda: f"nodes.{a.ids[i]}", "mode": lambda: _mode_place(a, i),
                  "group": lambda: _group_place(a, i), "outcome": lambda: _outcome_place(a, i)}
        _refuse(task, places[kind]())
    return a


def _refuse(task: Task, place: str) -> NoReturn:
    raise TaskFormatError("annotations (n, p_ci, cost_ci, x-...) are not kept in a .vaplan.npz file: "
                          "write this task as JSON or YAML", source=task.source, place=place)


def _blob(strings: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The UTF-8 bytes of ``strings`` one after the other, and each one's end offset."""
    parts = [s.encode("utf-8") for s in strings]
    ends = np.cumsum([len(p) for p in parts], dtype=np.int64) if parts else np.zeros(0, np.int64)
    return np.frombuffer(b"".join(parts), np.uint8), ends


def write_npz(task: Task, path: str | os.PathLike) -> None:
    """Write ``task`` as a ``.vaplan.npz`` file, atomically (a temporary file renamed over ``path``).

    Raises
    ------
    vaplan.errors.TaskFormatError
        When the task carries annotations.
    """
    a = task_arrays(task)
    meta = {"format": "vaplan/1", "layout": LAYOUT, "name": task.name, "units": task.units,
            "start": a.ids.index(task.start)}
    node_ids, node_ids_end = _blob(a.ids)
    sub_ids, sub_ids_end = _blob(list(task.subtasks))
    sub_text, sub_text_end = _blob(list(task.subtasks.values()))
    members = {
        "meta": np.frombuffer(json.dumps(meta).encode("utf-8"), np.uint8),
        "node_ids": node_ids, "node_ids_end": node_ids_end,
        "subtask_ids": sub_ids, "subtask_ids_end": sub_ids_end,
        "subtask_text": sub_text, "subtask_text_end": sub_text_end,
        "node_kind": a.kind, "node_subtask": a.node_sub, "node_modes": a.node_m0,
        "node_autonomous": a.node_auto, "node_manual": a.node_man,
        "mode_cost": a.mode_cost, "mode_grouped": a.grouped, "mode_groups": a.mode_g0,
        "group_failure_cost": a.group_fc, "group_failure_to": a.group_to, "group_outcomes": a.group_o0,
        "outcome_to": a.out_to, "outcome_p": a.out_p, "outcome_cost": a.out_cost,
    }
    from vaplan._files import atomic_output

    with atomic_output(path) as tmp, open(tmp, "wb") as fh:
        arrays: dict[str, Any] = {k: np.ascontiguousarray(v, MEMBERS[k]) for k, v in members.items()}
        np.savez(fh, **arrays)


# -- reading ----------------------------------------------------------------------------------------
class _Bad(Exception):
    """A problem of the file: ``(place, message)``."""


def _member(buf: bytearray, info: zipfile.ZipInfo) -> np.ndarray:
    """One member as a one-dimensional array of its expected dtype over ``buf`` (the whole file),
    checked before any array is made: storage, checksum, ``.npy`` header, dtype, shape, size."""
    name = info.filename[:-4]
    if info.compress_type != zipfile.ZIP_STORED:
        raise _Bad(name, "members must be stored uncompressed (as numpy.savez writes them)")
    h = info.header_offset
    if h < 0 or h + 30 > len(buf) or buf[h:h + 4] != b"PK\x03\x04":
        raise _Bad(name, "damaged archive (no local header)")
    name_len, extra_len = struct.unpack_from("<HH", buf, h + 26)
    start = h + 30 + name_len + extra_len
    end = start + info.file_size
    if end > len(buf):
        raise _Bad(name, "damaged archive (the member ends past the end of the file)")
    data = memoryview(buf)[start:end]
    if zlib.crc32(data) != info.CRC:
        raise _Bad(name, "damaged (checksum mismatch)")
    fh = io.BytesIO(data[:min(len(data), 1 << 16)])
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise _Bad(name, f"unsupported .npy version {version}")
    want = MEMBERS[name]
    if dtype != want or dtype.hasobject:
        raise _Bad(name, f"must hold {want.name} values, got {dtype.name}")
    if len(shape) != 1:
        raise _Bad(name, f"must be one-dimensional, got shape {shape}")
    header = fh.tell()
    if header + int(shape[0]) * want.itemsize != len(data):
        raise _Bad(name, f"holds {len(data) - header} bytes of data, its header says {int(shape[0]) * want.itemsize}")
    return np.frombuffer(buf, want, count=int(shape[0]), offset=start + header)


def _members(path: str, source: str) -> dict[str, np.ndarray]:
    from vaplan._files import read_regular
    from vaplan.model._read import MAX_FILE_BYTES

    data = read_regular(path, limit=MAX_FILE_BYTES, source=source, what=".vaplan.npz file", error=TaskFormatError)
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:  # a BytesIO of bytes shares them
            infos = {i.filename: i for i in zf.infolist()}
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, KeyError,
            NotImplementedError, struct.error) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _Bad("", f"not a readable .vaplan.npz file ({first[:200]})") from None
    names = {n[:-4] for n in infos if n.endswith(".npy")}
    extra = sorted(set(infos) - {f"{n}.npy" for n in MEMBERS})
    if extra:
        raise _Bad(extra[0][:100], "not a member of the format")
    missing = [n for n in MEMBERS if n not in names]
    if missing:
        raise _Bad(missing[0], "missing member")
    buf = bytearray(data)  # writable: the compiled kernels take read-only arrays as other types
    del data
    try:
        return {n: _member(buf, infos[f"{n}.npy"]) for n in MEMBERS}
    except _Bad:
        raise
    except (ValueError, SyntaxError, TypeError, OverflowError, MemoryError, struct.error) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _Bad("", f"not a readable .vaplan.npz file ({first[:200]})") from None


def _strings(blob: np.ndarray, ends: np.ndarray, member: str, *, ids: bool) -> list[str]:
    """The strings of a ``*_ids`` / ``*_text`` member (offsets and UTF-8 checked)."""
    if len(ends) and (ends[0] < 0 or (np.diff(ends) < 0).any() or ends[-1] != len(blob)) or (
            not len(ends) and len(blob)):
        raise _Bad(f"{member}_end", "offsets must rise from 0 to the length of " + member)
    if ids and len(ends) and (ends[0] == 0 or (np.diff(ends) == 0).any()):
        raise _Bad(member, "an id must not be empty")
    try:
        text = blob.tobytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _Bad(member, f"not valid UTF-8 (byte {exc.start})") from None
    if not len(ends):
        return []
    if text.isascii():
        if "\n" not in text:
            from vaplan.model import _fastkernels as K

            starts = np.concatenate([[0], ends[:-1]])
            spans = np.stack([starts, ends], axis=1)
            return K.gather_spans(blob, spans).tobytes().decode("ascii").split("\n")[:-1]
        bounds = [0, *ends.tolist()]
        return [text[s:e] for s, e in zip(bounds[:-1], bounds[1:], strict=True)]
    raw = blob.tobytes()
    bounds = [0, *ends.tolist()]
    return [raw[s:e].decode("utf-8") for s, e in zip(bounds[:-1], bounds[1:], strict=True)]


def _repeated(blob: np.ndarray, ends: np.ndarray) -> int:
    """The first string repeating an earlier one (-1 when none does)."""
    from vaplan.model import _fastkernels as K

    spans = np.stack([np.concatenate([[0], ends[:-1]]), ends], axis=1) if len(ends) else np.zeros((0, 2), np.int64)
    return int(K.index_ids(blob, spans)[1])


def _offsets(x: np.ndarray, name: str, count: int, total: int, *, strict: bool) -> None:
    """``x`` must be ``count + 1`` offsets rising (strictly: each range non-empty) from 0 to ``total``."""
    if len(x) != count + 1:
        raise _Bad(name, f"must hold {count + 1} offsets, got {len(x)}")
    steps = np.diff(x)
    if x[0] != 0 or x[-1] != total or (steps <= 0 if strict else steps < 0).any():
        what = "each range non-empty" if strict else "never falling"
        raise _Bad(name, f"offsets must rise from 0 to {total} ({what})")


def _indices(x: np.ndarray, name: str, hi: int, *, none: bool) -> None:
    """Every value of ``x`` an index below ``hi`` (or -1 when ``none``)."""
    low = -1 if none else 0
    bad = (x < low) | (x >= hi)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _Bad(name, f"[{i}] = {int(x[i])} is not {'-1 or ' if none else ''}an index below {hi}")


def _meta(raw: np.ndarray, n: int) -> dict[str, Any]:
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise _Bad("meta", "not UTF-8 JSON") from None
    if not isinstance(meta, dict):
        raise _Bad("meta", "must be a JSON object")
    if meta.get("format") != "vaplan/1":
        raise _Bad("meta", f"format must be 'vaplan/1', got {meta.get('format')!r:.80}")
    if meta.get("layout") != LAYOUT:
        raise _Bad("meta", f"layout must be {LAYOUT!r}, got {meta.get('layout')!r:.80} (written by another version?)")
    extra = sorted(set(meta) - {"format", "layout", "name", "units", "start"})
    if extra:
        raise _Bad("meta", f"unknown key {extra[0]!r:.80}")
    if not isinstance(meta.get("name"), str):
        raise _Bad("meta", "name must be a string")
    if meta.get("units") is not None and not isinstance(meta["units"], str):
        raise _Bad("meta", "units must be a string or null")
    start = meta.get("start")
    if not isinstance(start, int) or isinstance(start, bool) or not 0 <= start < n:
        raise _Bad("meta", f"start must be a node index below {n}, got {start!r:.80}")
    return meta


def _structure(m: dict[str, np.ndarray]) -> tuple[int, int, int, int]:
    """Check the offsets and indices; ``(nodes, modes, groups, outcomes)``."""
    kind = m["node_kind"]
    n, n_modes, n_groups, n_out = len(kind), len(m["mode_cost"]), len(m["group_failure_cost"]), len(m["outcome_p"])
    if not n:
        raise _Bad("node_kind", "must declare at least one node")
    for name, size in (("node_ids_end", n), ("node_subtask", n), ("node_autonomous", n), ("node_manual", n),
                       ("mode_grouped", n_modes), ("group_failure_to", n_groups), ("outcome_to", n_out),
                       ("outcome_cost", n_out), ("subtask_text_end", len(m["subtask_ids_end"]))):
        if len(m[name]) != size:
            raise _Bad(name, f"must hold {size} values (one per {name.split('_')[0]}), got {len(m[name])}")
    bad = (kind < GOAL) | (kind > ASSIGNABLE)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _Bad("node_kind", f"[{i}] = {int(kind[i])} is not 0 (goal), 1 (fixed) or 2 (assignable)")
    _offsets(m["node_modes"], "node_modes", n, n_modes, strict=False)
    _offsets(m["mode_groups"], "mode_groups", n_modes, n_groups, strict=True)
    _offsets(m["group_outcomes"], "group_outcomes", n_groups, n_out, strict=False)
    count = np.diff(m["node_modes"])
    want_lo = np.choose(kind, [0, 1, 1])
    want_hi = np.choose(kind, [0, 1, 2])
    bad = (count < want_lo) | (count > want_hi)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _Bad("node_modes", f"node {i} has {int(count[i])} modes, a {('goal', 'fixed', 'assignable')[kind[i]]} "
                   f"node has {int(want_lo[i])}-{int(want_hi[i])}")
    _node_modes(m, kind, count)
    one = ~m["mode_grouped"] & (np.diff(m["mode_groups"]) != 1)
    if one.any():
        raise _Bad("mode_groups", f"mode {int(np.flatnonzero(one)[0])} is written with next: exactly one group")
    _indices(m["node_subtask"][kind == ASSIGNABLE], "node_subtask", len(m["subtask_ids_end"]), none=False)
    if (m["node_subtask"][kind != ASSIGNABLE] != -1).any():
        raise _Bad("node_subtask", "must be -1 at goals and fixed nodes")
    _indices(m["group_failure_to"], "group_failure_to", n, none=True)
    _indices(m["outcome_to"], "outcome_to", n, none=False)
    return n, n_modes, n_groups, n_out


def _node_modes(m: dict[str, np.ndarray], kind: np.ndarray, count: np.ndarray) -> None:
    """``node_autonomous`` / ``node_manual``: -1 outside assignable nodes; inside, each -1 or one of
    the node's modes, together naming every mode once."""
    m0 = m["node_modes"][:-1]
    for name in ("node_autonomous", "node_manual"):
        x = m[name]
        off = x - m0
        bad = np.where(kind == ASSIGNABLE, (x != -1) & ((off < 0) | (off >= count)), x != -1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise _Bad(name, f"[{i}] = {int(x[i])} is not -1 or a mode of node {i}")
    auto, man = m["node_autonomous"], m["node_manual"]
    named = (auto >= 0).astype(np.int64) + (man >= 0)
    bad = (kind == ASSIGNABLE) & ((named != count) | ((auto == man) & (auto >= 0)))
    if bad.any():
        raise _Bad("node_manual", f"node {int(np.flatnonzero(bad)[0])}: its autonomous and manual mode must "
                   "name each of its modes once")


def read_npz(path: str | os.PathLike, *, source: str | None = None, warn: bool = True,
             stacklevel: int = 3) -> Task:
    """Read and check a ``.vaplan.npz`` file (see the module docstring).

    Raises
    ------
    vaplan.errors.TaskFormatError
        Naming the file and the member or key path of the first problem.
    """
    import warnings

    from vaplan.errors import VaplanWarning
    from vaplan.model._validate import PROB_TOL

    path = os.fspath(path)
    source = source or path
    try:
        m = _members(path, source)
        n, _, _, _ = _structure(m)
        meta = _meta(m["meta"], n)
        ids = _strings(m["node_ids"], m["node_ids_end"], "node_ids", ids=True)
        sub_ids = _strings(m["subtask_ids"], m["subtask_ids_end"], "subtask_ids", ids=True)
        texts = _strings(m["subtask_text"], m["subtask_text_end"], "subtask_text", ids=False)
        dup = _repeated(m["subtask_ids"], m["subtask_ids_end"])
        if dup >= 0:
            raise _Bad(f"subtasks.{sub_ids[dup]}", "duplicate key")
        dup = _repeated(m["node_ids"], m["node_ids_end"])
        if dup >= 0:
            raise _Bad(f"nodes.{ids[dup]}", "duplicate key")
    except _Bad as exc:
        place, msg = exc.args
        raise TaskFormatError(msg, source=source, place=place or None) from None
    a = TaskArrays(ids=ids, kind=m["node_kind"].astype(np.int64), sub_ids=sub_ids, node_sub=m["node_subtask"],
                   node_auto=m["node_autonomous"], node_man=m["node_manual"], node_m0=m["node_modes"],
                   mode_cost=m["mode_cost"], grouped=m["mode_grouped"], mode_g0=m["mode_groups"],
                   group_fc=m["group_failure_cost"], group_to=m["group_failure_to"], group_o0=m["group_outcomes"],
                   out_to=m["outcome_to"], out_p=m["outcome_p"], out_cost=m["outcome_cost"])
    problem = check_values(a, PROB_TOL)
    if problem is not None:
        raise TaskFormatError(problem[1], source=source, place=problem[0])
    task, notes = build_task(a, name=meta["name"], start=meta["start"], units=meta["units"],
                             subtasks=dict(zip(sub_ids, texts, strict=True)), source=source)
    if warn:
        for msg in notes:
            warnings.warn(f"{source}: {msg}", VaplanWarning, stacklevel=stacklevel)
    return task
