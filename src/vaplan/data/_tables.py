"""The trial store's tables (SQLAlchemy Core), the same on every database.

``events``   one row per validated execution (the :data:`~vaplan.data.schema.COLUMNS`), plus
             ``row_hash`` (unique, 16 bytes: the row's content hash), ``import_id`` and an
             autoincrement ``id`` (insertion order).
``imports``  one row per import: file name, ``file_hash`` (unique), format, counts, time.
``rejects``  every refused row: import, file, row number, reason, raw text.
``meta``     key/value: the row-hash scheme and the schema version.
``trial_tasks``  which task each trial ran: ``trial_id``, ``task_id`` (an explicit id, or
             ``name#hash``), the task's name, content hash and structure hash (the task's identity,
             :func:`~vaplan.data.store.task_structure_hash`). Schema version 2 added the table
             (older stores gain it when opened and keep their trials as "task unknown"), version 3
             the structure hash (older rows keep it empty and are matched by task name).
"""

from __future__ import annotations

from typing import Any

__all__ = ["define_tables"]


def define_tables(sa) -> tuple[Any, dict[str, Any]]:
    """``(metadata, {name: table})`` of a trial store (``sa`` is the ``sqlalchemy`` module)."""
    md = sa.MetaData()
    S, F, I = sa.String, sa.Float, sa.BigInteger  # noqa: E741, N806
    pk = sa.BigInteger().with_variant(sa.Integer, "sqlite")
    t_imports = sa.Table(
        "imports", md,
        sa.Column("id", pk, primary_key=True, autoincrement=True),
        sa.Column("file", sa.Text, nullable=False),
        sa.Column("file_hash", S(64), nullable=True, unique=True),
        sa.Column("format", S(16), nullable=False),
        sa.Column("rows", I, nullable=False),
        sa.Column("added", I, nullable=False),
        sa.Column("duplicates", I, nullable=False),
        sa.Column("rejected", I, nullable=False),
        sa.Column("imported_at", F, nullable=False),
    )
    t_events = sa.Table(
        "events", md,
        sa.Column("id", pk, primary_key=True, autoincrement=True),
        sa.Column("row_hash", sa.LargeBinary(16), nullable=False, unique=True),
        sa.Column("import_id", I, nullable=True),
        sa.Column("trial_id", sa.Text, nullable=False),
        sa.Column("operator", sa.Text, nullable=False),
        sa.Column("condition", sa.Text, nullable=False),
        sa.Column("trial_index", I, nullable=False),
        sa.Column("node", sa.Text, nullable=False),
        sa.Column("subtask", sa.Text, nullable=False),
        sa.Column("mode", S(16), nullable=False),
        sa.Column("start", F, nullable=False),
        sa.Column("end", F, nullable=False),
        sa.Column("result", S(16), nullable=False),
        sa.Column("next_node", sa.Text, nullable=False),
        sa.Column("level", I, nullable=True),
        sa.Column("plan", sa.Text, nullable=False),
        sa.Column("features", sa.Text, nullable=True),
    )
    t_rejects = sa.Table(
        "rejects", md,
        sa.Column("id", pk, primary_key=True, autoincrement=True),
        sa.Column("import_id", I, nullable=True),
        sa.Column("file", sa.Text, nullable=False),
        sa.Column("row", I, nullable=False),
        sa.Column("reason", sa.Text, nullable=False),
        sa.Column("raw", sa.Text, nullable=False),
    )
    t_meta = sa.Table(
        "meta", md,
        sa.Column("key", S(64), primary_key=True),
        sa.Column("value", sa.Text, nullable=False),
    )
    t_trial_tasks = sa.Table(
        "trial_tasks", md,
        sa.Column("trial_id", sa.Text, primary_key=True),
        sa.Column("task_id", sa.Text, primary_key=True),
        sa.Column("task_name", sa.Text, nullable=False),
        sa.Column("task_hash", S(64), nullable=True),
        sa.Column("recorded_at", F, nullable=False),
        sa.Column("task_structure", S(64), nullable=True),
    )
    return md, {"imports": t_imports, "events": t_events, "rejects": t_rejects, "meta": t_meta,
                "trial_tasks": t_trial_tasks}
