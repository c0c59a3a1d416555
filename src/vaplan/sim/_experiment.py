"""What the simulated cells' experiments share: the run directory with its trial store, and how a
phase's trials are cut into worker jobs."""

from __future__ import annotations

import math
import os

from vaplan.errors import InputError

__all__ = ["open_run", "trial_chunks"]


def open_run(out) -> tuple[str, object]:
    """Create the output directory ``out`` (the ``--out`` of an experiment) and open a fresh
    ``out/trials.db`` recorder (an earlier run's database and its WAL files are removed), each
    trial committed as a unit; ``(out as str, recorder)``."""
    from vaplan.runtime import open_recorder

    out = os.fspath(out)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output directory: {exc.strerror or exc}", source=out,
                         place="--out") from None
    db = os.path.join(out, "trials.db")
    for suffix in ("", "-wal", "-shm"):
        if os.path.exists(db + suffix):
            os.remove(db + suffix)
    return out, open_recorder(db, durability="trial")


def trial_chunks(trials: list[tuple[str, str, int]], *, per_operator: bool, workers: int,
                 max_size: int) -> list[list[tuple[str, str, int]]]:
    """``trials`` [(trial_id, operator, trial_index)] as jobs: one per operator, in order
    (``per_operator``: state that carries over an operator's trials), or consecutive runs of at
    most ``max_size`` spread over ``workers``.

    Examples
    --------
    >>> trial_chunks([("a", "op1", 1), ("b", "op2", 1), ("c", "op1", 2)], per_operator=True, workers=2, max_size=8)
    [[('a', 'op1', 1), ('c', 'op1', 2)], [('b', 'op2', 1)]]
    """
    if per_operator:
        by_op: dict[str, list] = {}
        for t in trials:
            by_op.setdefault(t[1], []).append(t)
        return list(by_op.values())
    size = max(1, min(max_size, math.ceil(len(trials) / max(1, workers))))
    return [trials[i:i + size] for i in range(0, len(trials), size)]
