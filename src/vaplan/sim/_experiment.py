"""How the simulated cells' experiments cut a phase's trials into worker jobs."""

from __future__ import annotations

import math

__all__ = ["trial_chunks"]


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
