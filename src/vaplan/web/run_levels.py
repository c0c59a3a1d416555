"""What the Run page's level slider chooses between: each level's predicted E(start) and
P(success), and the best level, under the policy a run starts with."""

from __future__ import annotations

import math
from typing import Any

import vaplan
from vaplan.errors import NotAChainError, VaplanError
from vaplan.model import Task

__all__ = ["run_levels", "levels_of"]


def levels_of(task: Task, vap: bool) -> tuple[list[dict[str, Any]], int | None]:
    """Per level (A_L for VAP, the VAP+ level otherwise) the planner's E(start) -- ``None`` when the
    plan never finishes (E = +inf) -- and its success probability P(reach a goal), and the best
    level: VAP's cheapest A_L (the lowest of equals, the level a run starts at by default), or the
    ladder's optimal level (the Plan page's ★); ``None`` when no level finishes. ``([], None)``
    when the planner refuses the task."""
    try:
        if vap:
            rows = [_level_row(lv) for lv in vaplan.vap(task).levels]
            finite = [r for r in rows if r["expected_cost"] is not None]
            return rows, (min(finite, key=lambda r: (r["expected_cost"], r["level"]))["level"] if finite else None)
        ladder = vaplan.levels(task)
    except VaplanError:
        return [], None
    rows = [_level_row(lv) for lv in ladder.levels]
    return rows, ladder.optimal_level if rows[ladder.optimal_level]["expected_cost"] is not None else None


def _level_row(level) -> dict[str, Any]:
    e = level.expected_cost
    sp = getattr(level, "success_probability", None)
    return {"level": level.level, "expected_cost": None if e is None or not math.isfinite(e) else float(e),
            "success_probability": None if sp is None else float(sp)}


def run_levels(task: Task) -> dict[str, Any]:
    """What the Run page's level slider chooses between for ``task`` before a run starts: the
    policy the ``vap`` choice runs (``"vap"``, VAP's A_L on a chain, or ``"vap+"``, the operator's
    ladder level), each level's predicted E(start) and P(success) (as the run state's
    ``predicted``) and the best level (``best_level``, as the run state's; ``None`` when none
    finishes)."""
    from vaplan.planners.vap import chain

    try:
        chain(task)
        policy = "vap"
    except NotAChainError:
        policy = "vap+"
    rows, best = levels_of(task, policy == "vap")
    return {"policy": policy, "levels": rows, "best_level": best, "units": task.units}
