"""Reading trial logs (CSV, JSON Lines, Parquet, ROS 2 bags) and writing them (CSV, Parquet).

Every reader produces raw columns and row numbers for :func:`vaplan.data.schema.normalize`; the
import itself (:func:`import_file`) is one transaction in the store.

CSV written here is safe to open in a spreadsheet: a text cell that starts like a formula (``=``,
``+``, ``-``, ``@``, a tab or a carriage return: the OWASP CSV-injection rule) is written with a
leading ``'``, which spreadsheets show as text; a text cell that already starts with quotes before
such a character gets one more. The CSV reader removes exactly one such quote, so an exported file
imports back to the same events.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from vaplan._files import atomic_output, check_regular
from vaplan.data.progress import Stages, stages
from vaplan.data.schema import COLUMNS, REQUIRED, normalize
from vaplan.data.store import ImportSummary, TrialStore
from vaplan.errors import InputError, require

__all__ = [
    "DEFAULT_TOPIC",
    "FORMATS",
    "detect_format",
    "read_events",
    "import_file",
    "import_files",
    "write_events",
    "file_hash",
]

DEFAULT_TOPIC = "/vaplan/events"
FORMATS = ("csv", "jsonl", "parquet", "rosbag")
#: A CSV text cell a spreadsheet would take for a formula (OWASP), behind any quotes already added.
_FORMULA = "^'*[=+\\-@\t\r]"
#: The text columns of the event schema (numbers are never quoted, nor unquoted).
_TEXT = ("trial_id", "operator", "condition", "node", "subtask", "mode", "result", "next_node", "plan", "features")


def _unquote_formulas(cols: dict) -> dict:
    """CSV text columns with the quote that :func:`write_events` put before a formula-like cell
    removed (once)."""
    pc = require("pyarrow.compute", "data")
    out = dict(cols)
    for c in _TEXT:
        if c in out and out[c] is not None:
            out[c] = pc.replace_substring_regex(out[c], pattern="^'('*[=+\\-@\t\r])", replacement="\\1")
    return out


def file_hash(path: str) -> str:
    """SHA-256 of a file's bytes (of every file in it, for a bag directory)."""
    h = hashlib.sha256()
    paths = [path]
    if os.path.isdir(path):
        paths = sorted(os.path.join(path, f) for f in os.listdir(path) if f != "metadata.yaml")
    for p in paths:
        check_regular(p)  # never hash /dev/zero or wait on a FIFO
        with open(p, "rb") as fh:
            for block in iter(partial(fh.read, 1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def detect_format(path: str) -> str:
    """``csv`` | ``jsonl`` | ``parquet`` | ``rosbag`` from the name (a directory is a rosbag2 bag,
    a ``.bag`` file a ROS 1 bag)."""
    low = path.lower()
    if os.path.isdir(path) or low.endswith((".db3", ".mcap", ".bag")):
        return "rosbag"
    if low.endswith((".parquet", ".pq")):
        return "parquet"
    if low.endswith((".jsonl", ".ndjson", ".json")):
        return "jsonl"
    if low.endswith((".csv", ".tsv", ".txt")):
        return "csv"
    raise InputError("unknown log format (use .csv, .jsonl, .parquet, a ROS 1 .bag, or a rosbag2 directory/.db3/.mcap)",
                     source=path)


# -- CSV -------------------------------------------------------------------------------------------
def _read_csv(path: str):
    pa = require("pyarrow", "data")
    pcsv = require("pyarrow.csv", "data")
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            header = next(csv.reader(fh), None)
    except UnicodeDecodeError as exc:
        raise InputError(f"not valid UTF-8 (byte {exc.start})", source=path) from None
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror}", source=path) from None
    if not header:
        raise InputError("empty file (no header row)", source=path)
    header = [h.strip() for h in header]
    _check_header(header, path)
    bad_rows: list[int] = []

    def on_invalid(row):
        bad_rows.append(row.number)
        return "skip"

    try:
        tbl = pcsv.read_csv(
            path,
            read_options=pcsv.ReadOptions(column_names=header, skip_rows=1, block_size=16 << 20),
            parse_options=pcsv.ParseOptions(invalid_row_handler=on_invalid, newlines_in_values=False),
            convert_options=pcsv.ConvertOptions(
                column_types={h: pa.string() for h in header}, strings_can_be_null=False,
                quoted_strings_can_be_null=False,
            ),
        )
    except pa.ArrowInvalid as exc:
        bad_rows.append(-1)
        _ = exc
    if bad_rows:
        return _read_csv_slow(path, header)
    cols = _unquote_formulas({h: tbl.column(h).combine_chunks() for h in header if h in COLUMNS})
    n = tbl.num_rows

    def raw(i: int) -> str:
        return ",".join(str(tbl.column(h)[i].as_py()) for h in header)

    return cols, np.arange(1, n + 1, dtype=np.int64), {}, raw


def _read_csv_slow(path: str, header: list[str]):
    """The exact path (Python csv module) for files with ragged rows: every row keeps its number."""
    pa = require("pyarrow", "data")
    want = [h for h in header if h in COLUMNS]
    pos = {h: header.index(h) for h in want}
    cols: dict[str, list] = {h: [] for h in want}
    type_errors: dict[int, str] = {}
    raws: list[str] = []
    with open(path, newline="", encoding="utf-8-sig") as fh:
        rd = csv.reader(fh)
        next(rd, None)
        for i, rec in enumerate(rd):
            raws.append(",".join(rec))
            if len(rec) != len(header):
                type_errors[i] = f"wrong number of fields (expected {len(header)}, got {len(rec)})"
            for h in want:
                j = pos[h]
                cols[h].append(rec[j] if j < len(rec) else "")
    n = len(raws)
    arrays = _unquote_formulas({h: pa.array(v, pa.string()) for h, v in cols.items()})
    return arrays, np.arange(1, n + 1, dtype=np.int64), type_errors, raws.__getitem__


def _check_header(header: list[str], path: str) -> None:
    seen = set()
    for h in header:
        if h in seen:
            raise InputError(f"column {h!r} appears twice", source=path, place="header")
        seen.add(h)
    missing = [c for c in REQUIRED if c not in seen]
    if missing:
        raise InputError(f"missing column(s): {', '.join(missing)}", source=path, place="header")


# -- JSON Lines / ROS bags: a sequence of JSON texts ---------------------------------------------------
def _from_json_texts(texts: list[str], path: str, what: str = "line"):
    """Raw columns from JSON objects (one per entry); bad JSON / wrong types become type errors."""
    pa = require("pyarrow", "data")
    cols: dict[str, list] = {c: [] for c in COLUMNS}
    type_errors: dict[int, str] = {}
    for i, text in enumerate(texts):
        try:
            obj = json.loads(text)
        except (ValueError, RecursionError) as exc:
            type_errors[i] = f"bad JSON ({str(exc).splitlines()[0]})"
            obj = {}
        if not isinstance(obj, dict):
            type_errors.setdefault(i, f"must be a JSON object, got {type(obj).__name__}")
            obj = {}
        for c in COLUMNS:
            v = obj.get(c)
            if c == "features" and isinstance(v, dict):
                v = json.dumps(v, sort_keys=True)
            elif c == "plan" and isinstance(v, list) and all(isinstance(x, str) for x in v):
                v = ",".join(v)
            if v is None or isinstance(v, str):
                cols[c].append(v)
            elif isinstance(v, bool) or not isinstance(v, int | float):
                type_errors.setdefault(i, f"{c}: wrong type ({type(v).__name__})")
                cols[c].append(None)
            elif c in ("trial_index", "level") and isinstance(v, float):
                if v.is_integer():
                    cols[c].append(str(int(v)))
                else:
                    type_errors.setdefault(i, f"{c}: must be an integer, got {v!r}")
                    cols[c].append(None)
            else:
                cols[c].append(repr(v) if isinstance(v, float) else str(v))
    arrays = {c: pa.array(v, pa.string()) for c, v in cols.items()}
    n = len(texts)
    return arrays, np.arange(1, n + 1, dtype=np.int64), type_errors, texts.__getitem__


def _read_jsonl(path: str):
    try:
        with open(path, encoding="utf-8-sig") as fh:
            lines = fh.read().splitlines()
    except UnicodeDecodeError as exc:
        raise InputError(f"not valid UTF-8 (byte {exc.start})", source=path) from None
    except OSError as exc:
        raise InputError(f"cannot read file: {exc.strerror}", source=path) from None
    # keep line numbers: blank lines are skipped but counted
    keep = [(i + 1, s) for i, s in enumerate(lines) if s.strip()]
    arrays, _, te, _raw = _from_json_texts([s for _, s in keep], path)
    rows = np.array([i for i, _ in keep], dtype=np.int64)
    return arrays, rows, te, (lambda i: keep[i][1])


# -- Parquet -----------------------------------------------------------------------------------------
def _read_parquet(path: str):
    pq = require("pyarrow.parquet", "data")
    pa = require("pyarrow", "data")
    try:
        tbl = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(f"cannot read Parquet: {exc}".splitlines()[0], source=path) from None
    _check_header(tbl.column_names, path)
    cols: dict[str, Any] = {}
    type_errors: dict[int, str] = {}
    for c in tbl.column_names:
        if c not in COLUMNS:
            continue
        a = tbl.column(c).combine_chunks()
        t = a.type
        if pa.types.is_dictionary(t):
            a = a.dictionary_decode()
            t = a.type
        if c == "features" and (pa.types.is_struct(t) or pa.types.is_map(t)):
            a = pa.array([None if v is None else json.dumps(dict(v), sort_keys=True, default=str) for v in a.to_pylist()], pa.string())
        elif pa.types.is_boolean(t) or pa.types.is_nested(t) or pa.types.is_binary(t):
            for i in range(len(a)):
                type_errors.setdefault(i, f"{c}: wrong type ({t})")
            a = pa.nulls(len(a), pa.string())
        elif c in ("trial_index", "level") and pa.types.is_floating(t):
            v = a.to_numpy(zero_copy_only=False)
            bad = ~np.isnan(v) & (v != np.floor(v))
            for i in np.flatnonzero(bad).tolist():
                type_errors.setdefault(i, f"{c}: must be an integer, got {v[i]!r}")
            a = pa.array(np.where(np.isnan(v) | bad, 0, v).astype(np.int64), mask=np.isnan(v) | bad)
        cols[c] = a
    n = tbl.num_rows

    def raw(i: int) -> str:
        return json.dumps({k: tbl.column(k)[i].as_py() for k in tbl.column_names}, default=str)

    return cols, np.arange(1, n + 1, dtype=np.int64), type_errors, raw


# -- ROS bags ----------------------------------------------------------------------------------------
def _read_rosbag1(path: str, topic: str):
    """JSON texts of the executions in a ROS 1 bag: ``vaplan_msgs/Event`` (kind ``execution``, the
    row in ``json``, as ``vaplan ros executive`` publishes it) or ``std_msgs/String`` JSON."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    texts: list[str] = []
    try:
        with AnyReader([Path(path)]) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
                raise InputError(f"no topic {topic} in the bag (topics: {have})", source=path)
            for conn, _t, data in reader.messages(connections=conns):
                if conn.msgtype not in ("vaplan_msgs/msg/Event", "std_msgs/msg/String"):
                    raise InputError(f"topic {topic} carries {conn.msgtype}, not vaplan_msgs/Event or "
                                     "std_msgs/String", source=path)
                msg: Any = reader.deserialize(data, conn.msgtype)
                if conn.msgtype == "std_msgs/msg/String":
                    texts.append(msg.data)
                elif msg.kind == "execution":
                    texts.append(msg.json)
    except InputError:
        raise
    except Exception as exc:  # rosbags raises its own ReaderError family
        raise InputError(f"cannot read ROS 1 bag: {exc}".splitlines()[0], source=path) from None
    return _from_json_texts(texts, path, what="message")


def _read_rosbag(path: str, topic: str = DEFAULT_TOPIC):
    require("rosbags", "data")
    if os.path.isfile(path) and path.lower().endswith(".bag"):
        return _read_rosbag1(path, topic)
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    bag = path
    if not os.path.isdir(bag):  # a bare .db3/.mcap: its directory holds metadata.yaml
        bag = os.path.dirname(os.path.abspath(path))
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    texts: list[str] = []
    try:
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
                raise InputError(f"no topic {topic} in the bag (topics: {have})", source=path)
            for conn, _t, data in reader.messages(connections=conns):
                if conn.msgtype != "std_msgs/msg/String":
                    raise InputError(f"topic {topic} carries {conn.msgtype}, not std_msgs/msg/String", source=path)
                msg: Any = typestore.deserialize_cdr(data, conn.msgtype)
                texts.append(msg.data)
    except InputError:
        raise
    except Exception as exc:  # rosbags raises its own ReaderError family
        raise InputError(f"cannot read ROS 2 bag: {exc}".splitlines()[0], source=path) from None
    # rows are message numbers on the topic, from 1
    return _from_json_texts(texts, path, what="message")


def read_events(path: str, *, fmt: str | None = None, task=None, topic: str = DEFAULT_TOPIC):
    """Read and validate a log file.

    Parameters
    ----------
    path : str
        The log file.
    fmt : {"csv", "jsonl", "parquet", "rosbag"}, optional
        The file's format; by default guessed from the name.
    task : Task, optional
        Check the rows against this task (node, mode and outcome names).
    topic : str, default "/vaplan/events"
        The topic read from a rosbag.

    Returns
    -------
    tuple
        ``(table, rejects, rows, format)``: the valid rows as a pyarrow Table, the rejected
        rows, the number of rows read and the format read.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError("no such file", source=path)
    fmt = fmt or detect_format(path)
    if fmt not in FORMATS:
        raise InputError(f"unknown format {fmt!r} (one of {', '.join(FORMATS)})", source=path)
    if fmt == "rosbag":
        cols, rows, te, raw = _read_rosbag(path, topic)
    else:
        cols, rows, te, raw = {"csv": _read_csv, "jsonl": _read_jsonl, "parquet": _read_parquet}[fmt](path)
    table, rejects = normalize(cols, rows=rows, task=task, source=path, type_errors=te, raw_text=raw)
    return table, rejects, len(rows), fmt


def import_file(
    store: TrialStore,
    path: str,
    *,
    task=None,
    fmt: str | None = None,
    topic: str = DEFAULT_TOPIC,
    progress: bool | Stages = False,
    task_id: str | None = None,
    strict: bool = False,
    on_chunk: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Import one log file into ``store`` in one transaction (idempotent by the file's content hash).

    Rejected rows are stored in the rejects table and listed in the summary; valid rows already in
    the store (same content) are counted as duplicates and not added again.

    Parameters
    ----------
    store : TrialStore
        The destination (:func:`open_store`).
    path : str
        The log file.
    task : Task, optional
        The task the rows are checked against; the file's trials are recorded as its trials.
    fmt : {"csv", "jsonl", "parquet", "rosbag"}, optional
        The file's format; by default guessed from the name.
    topic : str, default "/vaplan/events"
        The topic read from a rosbag.
    progress : bool or Stages, default False
        ``True`` shows a bar (reading, hashing, inserting) on a terminal for long files.
    task_id : str, optional
        The task id the trials are recorded under (instead of, or besides, ``task``).
    strict : bool, default False
        All or nothing: with any rejected row nothing is written (the summary lists the rejects,
        ``added`` is 0 and the file is not recorded, so importing it again finds them again).
    on_chunk : callable, optional
        ``on_chunk(loaded, total)`` after each chunk of rows is loaded, before the commit
        (:meth:`TrialStore.add_table`).

    Returns
    -------
    ImportSummary
        What the import did. A file imported before (same content) is ``skipped``, with the
        ``rows`` and ``rejected`` counts of that first import.

    Raises
    ------
    vaplan.errors.InputError
        For an unknown format or an unreadable file.
    """
    return import_files(store, [path], task=task, fmt=fmt, topic=topic, progress=progress, task_id=task_id,
                        strict=strict, on_chunk=on_chunk)[0]


def import_files(
    store: TrialStore,
    paths,
    *,
    task=None,
    fmt: str | None = None,
    topic: str = DEFAULT_TOPIC,
    progress: bool | Stages = False,
    task_id: str | None = None,
    strict: bool = False,
    on_chunk: Callable[[int, int], None] | None = None,
) -> list[ImportSummary]:
    """Import log files into ``store`` (:func:`import_file` for each, one transaction per file).

    With ``strict`` the import is all or nothing: every file is read and validated first, and when
    any row of any file is rejected nothing at all is written (each summary lists its rejects, with
    ``added`` 0). A file imported before whose first import had rejected rows counts as rejected.
    """
    def read(p) -> ImportSummary | _Read:
        return _read_for_import(store, os.fspath(p), task=task, fmt=fmt, topic=topic, progress=progress)

    if strict:
        first = [read(p) for p in paths]
        if any(r.rejected if isinstance(r, ImportSummary) else r.rejects for r in first):
            for r in first:
                if isinstance(r, _Read):
                    r.close()
            return [r if isinstance(r, ImportSummary) else
                    ImportSummary(r.path, r.fmt, r.rows, 0, 0, len(r.rejects), rejects=tuple(r.rejects))
                    for r in first]
        pending = iter(first)
    out = []
    for p in paths:
        r = next(pending) if strict else read(p)
        if isinstance(r, ImportSummary):
            out.append(r)
            continue
        try:
            out.append(store.add_table(
                r.table, file=r.path, file_hash=r.digest, format=r.fmt, rows_read=r.rows, rejects=r.rejects,
                task=task, task_id=task_id, on_chunk=on_chunk,
                progress=r.bar if r.bar.enabled else progress,  # the row count decides when the size did not
            ))
        finally:
            r.close()
    return out


@dataclass
class _Read:
    """A log file read and validated for import (its progress bar still open)."""

    path: str
    table: Any
    rejects: list
    rows: int
    fmt: str
    digest: str
    bar: Any
    owned: bool

    def close(self) -> None:
        if self.owned:
            self.bar.close()


def _read_for_import(store: TrialStore, path: str, *, task, fmt, topic, progress) -> ImportSummary | _Read:
    """Read and validate ``path`` for import, or the ``skipped`` summary of a file imported before
    (its rows and rejects counted as they were then)."""
    check_regular(path, allow_dir=True)
    digest = file_hash(path)
    fmt = fmt or detect_format(path)
    before = store.import_record(digest)
    if before is not None:
        return ImportSummary(path, fmt, int(before["rows"]), 0, 0, int(before["rejected"]), skipped=True)
    size = sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path)) if os.path.isdir(path) else os.path.getsize(path)
    bar, owned = stages(progress, rows=size // 40)  # a CSV row has 40 bytes or more
    try:
        bar.stage(f"reading and validating {os.path.basename(path)}")
        table, rejects, n_read, fmt = read_events(path, fmt=fmt, task=task, topic=topic)
    except BaseException:
        if owned:
            bar.close()
        raise
    return _Read(path, table, rejects, n_read, fmt, digest, bar, owned)


def write_events(table, path: str, *, fmt: str | None = None) -> int:
    """Write an event table to CSV, JSON Lines or Parquet.

    Parameters
    ----------
    table : pyarrow.Table
        Events in the trial-store schema.
    path : str
        The destination.
    fmt : {"csv", "jsonl", "parquet"}, optional
        The format; by default taken from the file name.

    Returns
    -------
    int
        The number of rows written.
    """
    pa = require("pyarrow", "data")
    path = os.fspath(path)
    low = path.lower()
    fmt = fmt or ("parquet" if low.endswith((".parquet", ".pq")) else "jsonl" if low.endswith((".jsonl", ".ndjson")) else "csv")
    if fmt not in ("parquet", "jsonl", "csv"):
        raise InputError(f"unknown export format {fmt!r} (csv, parquet or jsonl)", source=path)
    with atomic_output(path) as tmp:
        if fmt == "parquet":
            pq = require("pyarrow.parquet", "data")
            pq.write_table(table, tmp)
        elif fmt == "jsonl":
            with open(tmp, "w", encoding="utf-8") as fh:
                for r in table.to_pylist():
                    fh.write(json.dumps({k: v for k, v in r.items() if v is not None}) + "\n")
        elif fmt == "csv":
            # plain text columns: numbers in shortest round-trip form, nulls empty
            pc = require("pyarrow.compute", "data")
            cols = []
            carriage = False  # the csv writer quotes a \n in a value, not a \r
            for c in table.column_names:
                t = table.schema.field(c).type
                a = table.column(c)
                if pa.types.is_string(t) or pa.types.is_large_string(t):  # formula-like text is quoted
                    a = pc.if_else(pc.match_substring_regex(a, _FORMULA), pc.binary_join_element_wise("'", a, ""), a)
                    carriage = carriage or bool(pc.any(pc.match_substring(a, "\r")).as_py())
                v = a.to_pylist()
                if pa.types.is_floating(t):
                    v = ["" if x is None else repr(x) for x in v]
                else:
                    v = ["" if x is None else str(x) for x in v]
                cols.append(v)
            buf = io.StringIO()
            w = csv.writer(buf, lineterminator="\n")
            w.writerow(table.column_names)
            if carriage:  # rows with a \r in a value are written (quoted) by hand
                for row in zip(*cols, strict=True):
                    if any("\r" in x for x in row):
                        buf.write(",".join('"' + x.replace('"', '""') + '"' for x in row) + "\n")
                    else:
                        w.writerow(row)
            else:
                w.writerows(zip(*cols, strict=True))
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write(buf.getvalue())
    return table.num_rows


def write_rosbag(table, path: str, *, topic: str = DEFAULT_TOPIC, storage: str = "sqlite3") -> int:
    """Write events as JSON strings (``std_msgs/msg/String``) on ``topic`` of a new rosbag2 bag.

    Parameters
    ----------
    table : pyarrow.Table
        Events in the trial-store schema.
    path : str
        The bag directory to create.
    topic : str, default "/vaplan/events"
        The topic the messages go on.
    storage : {"sqlite3", "mcap"}, default "sqlite3"
        The bag's storage plugin.

    Returns
    -------
    int
        The number of messages written.
    """
    require("rosbags", "data")
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    String = ts.types["std_msgs/msg/String"]  # noqa: N806
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conn = w.add_connection(topic, String.__msgtype__, typestore=ts)
        for i, r in enumerate(table.to_pylist()):
            msg = String(data=json.dumps({k: v for k, v in r.items() if v is not None}))
            w.write(conn, 1_000_000_000 + i, ts.serialize_cdr(msg, String.__msgtype__))
    return table.num_rows
