"""Predicted vs measured cost per autonomy level (thesis Tables 6.3 and 6.4, "Av. Error").

A trial's measured cost is the sum of its execution durations (retries and recovery rows included)
and the outcome costs of the transitions it took, plus the failure cost of the group where it ended
in a fault, unless a recovery row logged the recovery time (then that time is already in the sum).
Trials are grouped by their ``level``; trials with only a ``plan`` are placed at the ladder level
with that plan's autonomous subtasks. The prediction is the planner's E(start) at that level.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from vaplan.data.schema import RECOVERY
from vaplan.errors import InputError, VaplanWarning, require

__all__ = ["LevelComparison", "CompareResult", "compare", "trial_costs", "plot_compare"]


@dataclass(frozen=True)
class LevelComparison:
    level: int
    predicted: float
    measured: float
    n: int
    stderr: float | None

    def to_dict(self) -> dict:
        return {"level": self.level, "predicted": self.predicted, "measured": self.measured, "n": self.n,
                "stderr": self.stderr}


@dataclass(frozen=True)
class CompareResult:
    """``to_dict()`` is the JSON of ``vaplan compare --json``."""

    levels: tuple[LevelComparison, ...]
    average_error: float | None
    task: str = ""
    units: str | None = None

    def to_dict(self) -> dict:
        return {"levels": [lv.to_dict() for lv in self.levels], "average_error": self.average_error}


def trial_costs(task, events) -> dict[str, tuple[float, int | None, str]]:
    """trial_id -> (measured cost, level or None, plan text) for trials recording a level or plan."""
    from vaplan.data.synth import _chosen_groups

    rows = events.select(["trial_id", "node", "mode", "start", "end", "result", "next_node", "level", "plan"]).to_pylist()
    trials: dict[str, list[dict]] = {}
    for r in rows:
        if r["level"] is None and not r["plan"]:
            continue
        trials.setdefault(r["trial_id"], []).append(r)
    from vaplan.planners import levels as ladder_of

    ladder = ladder_of(task).levels
    out: dict[str, tuple[float, int | None, str]] = {}
    groups_cache: dict[frozenset, dict] = {}
    for tid, rs in trials.items():
        rs.sort(key=lambda r: r["start"])
        level = next((r["level"] for r in rs if r["level"] is not None), None)
        plan = next((r["plan"] for r in rs if r["plan"]), "")
        auto = frozenset(p.strip() for p in plan.split(",") if p.strip()) if plan else (
            frozenset(ladder[level].autonomous) if level is not None and 0 <= level < len(ladder) else frozenset()
        )
        if auto not in groups_cache:
            groups_cache[auto] = _chosen_groups(task, auto)
        chosen = groups_cache[auto]
        total = 0.0
        for r in rs:
            total += r["end"] - r["start"]
            nd = task.nodes.get(r["node"])
            if r["result"] == "success" and nd is not None and r["mode"] in nd.modes:
                g = nd.modes[r["mode"]].groups[chosen[(r["node"], r["mode"])]]
                o = next((o for o in g.outcomes if o.to == r["next_node"]), None)
                if o is None:
                    o = next((o for gg in nd.modes[r["mode"]].groups for o in gg.outcomes if o.to == r["next_node"]), None)
                total += o.cost if o is not None else 0.0
        last = next((r for r in reversed(rs) if r["mode"] != RECOVERY), None)
        recovered = rs[-1]["mode"] == RECOVERY
        if last is not None and last["result"] == "fault" and not recovered:
            nd = task.nodes.get(last["node"])
            if nd is not None and last["mode"] in nd.modes:
                total += nd.modes[last["mode"]].groups[chosen[(last["node"], last["mode"])]].failure_cost
        out[tid] = (total, level, plan)
    return out


def compare(task, events) -> CompareResult:
    """Measured mean trial cost per autonomy level against the planner's prediction."""
    from vaplan.planners import levels as ladder_of

    ladder = ladder_of(task).levels
    by_plan = {frozenset(lv.autonomous): lv.level for lv in ladder}
    sw = set(task.switchable)
    costs = trial_costs(task, events)
    per: dict[int, list[float]] = {}
    off = 0
    for total, level, plan in costs.values():
        if level is None:
            level = by_plan.get(frozenset(p.strip() for p in plan.split(",") if p.strip()) & sw)
            if level is None:
                off += 1
                continue
        if not 0 <= level < len(ladder):
            off += 1
            continue
        per.setdefault(level, []).append(total)
    if off:
        warnings.warn(f"{off} trial(s) ran a level or plan not on the task's ladder; left out", VaplanWarning, stacklevel=2)
    rows = []
    for lv in sorted(per):
        x = np.asarray(per[lv])
        se = float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else None
        rows.append(LevelComparison(lv, float(ladder[lv].expected_cost), float(x.mean()), len(x), se))
    errs = [(r.measured - r.predicted) / r.measured for r in rows if r.measured > 0]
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
    ax.plot(lv, [r.predicted for r in result.levels], "o-", label="predicted E(start)")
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
