"""Predicted vs measured cost per autonomy level (thesis Tables 6.3 and 6.4, "Av. Error").

A trial's measured cost is the sum of its execution durations (retries and recovery rows included;
hold rows, time the robot was held, left out)
and the outcome costs of the transitions it took, plus the failure cost of every fault it paid for:
the fault that ended it and each fault its group continues from (``failure_to``: restarts, loops
back), unless a recovery row logged that recovery (then its time is already in the sum). A fault
followed by more executions in a group without ``failure_to`` (the executive's ``reset`` or
hand-over) costs only the re-run's time. That is the time to finish, restarts included.
Trials are grouped by their ``level``; trials with only a ``plan`` are placed at the ladder level
with that plan's autonomous subtasks. The prediction is the planner's E(start) at that level (``inf``
when the level never finishes: JSON ``null``), beside its success probability P(reach a goal) and
the measured share of trials that reached a goal.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from vaplan._checks import clamp_probability
from vaplan._text import plural
from vaplan.errors import InputError, VaplanWarning, require
from vaplan.model import HOLD, RECOVERY

__all__ = ["LevelComparison", "CompareResult", "compare", "trial_costs", "plot_compare"]


@dataclass(frozen=True)
class LevelComparison:
    """One level: predicted E(start) (``inf``: never finishes) and success probability, against the
    measured mean trial cost, its standard error and the measured share of successful trials."""

    level: int
    predicted: float
    measured: float
    n: int
    stderr: float | None
    success_probability: float = 1.0
    measured_success: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    def to_dict(self) -> dict:
        """One entry of ``levels`` in ``vaplan compare --json`` (``predicted`` ``null``: never finishes)."""
        return {"level": self.level, "predicted": _finite_or_none(self.predicted), "measured": self.measured,
                "n": self.n, "stderr": self.stderr, "success_probability": self.success_probability,
                "measured_success": self.measured_success}


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class CompareResult:
    """Measured trial cost per autonomy level against the planner's prediction.

    ``to_dict()`` is the JSON of ``vaplan compare --json``.

    Attributes
    ----------
    levels : tuple of LevelComparison
        One comparison per level with data.
    average_error : float or None
        The mean of ``(measured - predicted) / measured`` over levels with a finite prediction
        (None when there is none).
    task : str
        The task's name.
    units : str or None
        The task's cost units.
    """

    levels: tuple[LevelComparison, ...]
    average_error: float | None
    task: str = ""
    units: str | None = None

    def to_dict(self) -> dict:
        """The JSON of ``vaplan compare --json``.

        Returns
        -------
        dict
            Keys ``levels`` (a list of :meth:`LevelComparison.to_dict`), ``average_error``, ``task``
            and ``units``.
        """
        return {"levels": [lv.to_dict() for lv in self.levels], "average_error": self.average_error,
                "task": self.task, "units": self.units}


def trial_costs(task, events) -> dict[str, tuple[float, int | None, str]]:
    """trial_id -> (measured cost, level or None, plan text) for trials recording a level or plan."""
    return {tid: (c, lv, plan) for tid, (c, lv, plan, _) in _trials(task, events).items()}


def _trials(task, events) -> dict[str, tuple[float, int | None, str, bool]]:
    """trial_id -> (measured cost, level or None, plan text, reached a goal)."""
    from vaplan.engine import chosen_groups

    rows = events.select(["trial_id", "node", "mode", "start", "end", "result", "next_node", "level", "plan"]).to_pylist()
    trials: dict[str, list[dict]] = {}
    for r in rows:
        if r["level"] is None and not r["plan"]:
            continue
        trials.setdefault(r["trial_id"], []).append(r)
    from vaplan.planners import levels as ladder_of

    ladder = ladder_of(task).levels
    sw = set(task.switchable)
    out: dict[str, tuple[float, int | None, str, bool]] = {}
    groups_cache: dict[frozenset, dict] = {}
    for tid, rs in trials.items():
        rs.sort(key=lambda r: r["start"])
        level = next((r["level"] for r in rs if r["level"] is not None), None)
        plan = next((r["plan"] for r in rs if r["plan"]), "")
        auto = frozenset(p.strip() for p in plan.split(",") if p.strip()) if plan else (
            frozenset(ladder[level].autonomous) if level is not None and 0 <= level < len(ladder) else frozenset()
        )
        if auto not in groups_cache:
            groups_cache[auto] = chosen_groups(task, sorted(auto & sw), every_mode=True)
        cost, reached = _trial_cost(task, rs, groups_cache[auto])
        out[tid] = (cost, level, plan, reached)
    return out


def _trial_cost(task, rs: list[dict], chosen) -> tuple[float, bool]:
    """The measured cost of one trial's rows (in time order) and whether it reached a goal."""
    rs = [r for r in rs if r["mode"] != HOLD]  # time held is not module time
    total = 0.0
    last_exec = max((i for i, r in enumerate(rs) if r["mode"] != RECOVERY), default=-1)
    for i, r in enumerate(rs):
        total += r["end"] - r["start"]
        nd = task.nodes.get(r["node"])
        if nd is None or r["mode"] not in nd.modes:
            continue
        md = nd.modes[r["mode"]]
        g = md.groups[chosen.get((r["node"], r["mode"]), 0)]
        if r["result"] == "success":
            o = next((o for o in g.outcomes if o.to == r["next_node"]), None)
            if o is None:
                o = next((o for gg in md.groups for o in gg.outcomes if o.to == r["next_node"]), None)
            total += o.cost if o is not None else 0.0
        elif r["result"] == "fault":
            recovered = i + 1 < len(rs) and rs[i + 1]["mode"] == RECOVERY
            if not recovered and (i == last_exec or g.failure_to is not None):
                total += g.failure_cost
    last = rs[last_exec] if last_exec >= 0 else None
    reached = (last is not None and last["result"] == "success" and last["next_node"] in task.nodes
               and task.nodes[last["next_node"]].is_goal)
    return total, reached


def compare(task, events) -> CompareResult:
    """Measured mean trial cost per autonomy level against the planner's prediction.

    Parameters
    ----------
    task : Task
        The task the trials ran.
    events : pyarrow.Table
        Events in the store's schema.

    Returns
    -------
    CompareResult
        Per level of the task's VAP+ ladder (Alg. 3.1) with trials, the predicted E(start)
        against the measured mean trial cost.
    """
    from vaplan.engine import expected_cost
    from vaplan.planners import levels as ladder_of

    ladder = ladder_of(task).levels
    by_plan = {frozenset(lv.autonomous): lv.level for lv in ladder}
    sw = set(task.switchable)
    per: dict[int, list[tuple[float, bool]]] = {}
    off = 0
    for total, level, plan, reached in _trials(task, events).values():
        if level is None:
            level = by_plan.get(frozenset(p.strip() for p in plan.split(",") if p.strip()) & sw)
            if level is None:
                off += 1
                continue
        if not 0 <= level < len(ladder):
            off += 1
            continue
        per.setdefault(level, []).append((total, reached))
    if off:
        warnings.warn(f"{plural(off, 'trial')} ran a level or plan not on the task's ladder; left out", VaplanWarning, stacklevel=2)
    rows = []
    for lv in sorted(per):
        x = np.asarray([c for c, _ in per[lv]])
        se = float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else None
        pred = expected_cost(task, ladder[lv].autonomous)
        rows.append(LevelComparison(lv, float(pred.expected_cost), float(x.mean()), len(x), se,
                                    float(pred.success_probability), sum(r for _, r in per[lv]) / len(x)))
    errs = [(r.measured - r.predicted) / r.measured for r in rows if r.measured > 0 and math.isfinite(r.predicted)]
    avg = float(np.mean(errs)) if errs else None
    return CompareResult(tuple(rows), avg, task.name, task.units)


def plot_compare(result: CompareResult, path: str) -> None:
    """Predicted and measured cost per level (error bars: 2 standard errors) to an image file."""
    require("matplotlib", "base")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not result.levels:
        raise InputError("no trials with a level or plan to plot", source=path)
    lv = [r.level for r in result.levels]
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(lv, [r.predicted if math.isfinite(r.predicted) else np.nan for r in result.levels], "o-",
            label="predicted E(start)")
    ax.errorbar(lv, [r.measured for r in result.levels], yerr=[2 * (r.stderr or 0) for r in result.levels],
                fmt="s--", capsize=3, label="measured (±2 s.e.)")
    ax.set_xlabel("autonomy level")
    ax.set_ylabel(f"cost ({result.units})" if result.units else "cost")
    err = "n/a" if result.average_error is None else f"{100 * result.average_error:+.1f}%"
    ax.set_title(f"{result.task}: Av. error {err}")
    ax.legend()
    fig.tight_layout()
    from vaplan._files import save_figure

    save_figure(fig, path, dpi=110)
    plt.close(fig)
