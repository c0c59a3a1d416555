"""What the Data page shows: trials in the store, fitted parameters with their intervals,
per-operator plans, and predicted vs measured cost per level (thesis Table 6.3 layout).

Thin views over :mod:`vaplan.data` (``open_store``, ``fit``, ``fit_groups``, ``compare``); every
function returns JSON-ready dicts. Warnings of the fitting code are returned, not raised.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from typing import Any

import vaplan
from vaplan._checks import check_choice
from vaplan.data.schema import NOT_EXECUTIONS
from vaplan.model import Task

__all__ = ["FILTER_KEYS", "GROUP_KEYS", "trials_view", "fit_view", "operator_plans", "compare_view", "parse_filters"]

#: Filters the Data page offers (a subset of ``vaplan.data.WHERE_KEYS``).
FILTER_KEYS = ("operator", "condition", "trial_index", "level", "result", "trial_id")
#: Columns predicted-vs-measured may be split by (Table 6.3 splits by trial).
GROUP_KEYS = ("trial_index", "condition", "operator")


def _f(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def parse_filters(params: Mapping[str, str]) -> dict[str, Any]:
    """Filters from query parameters (empty values ignored; integers for trial_index and level)."""
    out: dict[str, Any] = {}
    for k in FILTER_KEYS:
        v = params.get(k)
        if v is None or v == "":
            continue
        if k in ("trial_index", "level"):
            from vaplan.data.schema import check_int64

            out[k] = check_int64(v, name=k, place=k)
        else:
            out[k] = str(v)[:200]
    return out


def _events(store, where: Mapping[str, Any], task: Task | None = None):
    """The events matching ``where``; with ``task``, only the trials of that task (by name) and
    those whose task was never recorded."""
    w = {k: v for k, v in where.items() if k != "result"}
    table = store.events(where=w or None, task=task)
    if "result" in where and table.num_rows:
        import pyarrow as pa
        import pyarrow.compute as pc

        keep = sorted(t for t, r in _trial_results(table).items() if r == where["result"])
        table = table.filter(pc.is_in(table.column("trial_id"), value_set=pa.array(keep, pa.string())))
    return table


def _trial_results(table) -> dict[str, str]:
    """trial_id -> result of its last execution row (success at a goal, fault, ...)."""
    out: dict[str, str] = {}
    for tid, mode, res in zip(table.column("trial_id").to_pylist(), table.column("mode").to_pylist(),
                              table.column("result").to_pylist(), strict=True):
        if mode not in NOT_EXECUTIONS:
            out[tid] = res
    return out


def _distinct(store, col: str, limit: int = 200) -> list[Any]:
    vals = store.events(columns=(col,)).column(col).unique().to_pylist()
    vals = [v for v in vals if v is not None]
    return sorted(vals, key=lambda v: (str(type(v)), v))[:limit]


def trials_view(store, task: Task | None, where: Mapping[str, Any], *, limit: int = 500) -> dict[str, Any]:
    """One row per trial: who, condition, index, level/plan, events, result, duration and cost."""
    table = _events(store, where, task)
    rows: dict[str, dict[str, Any]] = {}
    cols = {c: table.column(c).to_pylist() for c in ("trial_id", "operator", "condition", "trial_index", "mode",
                                                       "start", "end", "result", "level", "plan")}
    for i in range(table.num_rows):
        tid = cols["trial_id"][i]
        r = rows.get(tid)
        if r is None:
            r = rows[tid] = {"trial_id": tid, "operator": cols["operator"][i], "condition": cols["condition"][i],
                             "trial_index": cols["trial_index"][i], "level": cols["level"][i], "plan": cols["plan"][i],
                             "events": 0, "start": cols["start"][i], "end": cols["end"][i], "result": None,
                             "manual": 0, "autonomous": 0}
        r["events"] += 1
        r["start"] = min(r["start"], cols["start"][i])
        r["end"] = max(r["end"], cols["end"][i])
        m = cols["mode"][i]
        if m in ("manual", "autonomous"):
            r[m] += 1
        if m not in NOT_EXECUTIONS:
            r["result"] = cols["result"][i]
        if r["level"] is None and cols["level"][i] is not None:
            r["level"] = cols["level"][i]
    warn: list[str] = []
    if task is not None and rows:
        from vaplan.data.compare import trial_costs

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                costs = trial_costs(task, table)
            except Exception as exc:  # noqa: BLE001 - a skeleton mismatch is shown, not fatal
                costs = {}
                warn.append(f"costs not computed: {exc}")
        warn += [str(w.message) for w in caught]
        for tid, (c, _lv, _plan) in costs.items():
            if tid in rows:
                rows[tid]["cost"] = _f(c)
    out = list(rows.values())
    for r in out:
        r["duration"] = _f(r["end"] - r["start"])
        r.setdefault("cost", None)
    total = len(out)
    return {"trials": out[-limit:][::-1], "total": total, "shown": min(total, limit), "events": table.num_rows,
            "filters": {k: _distinct(store, k) for k in ("operator", "condition", "trial_index", "level")},
            "where": dict(where), "warnings": warn}


def _mode_rows(fr) -> list[dict[str, Any]]:
    rows = []
    task = fr.task
    for m in fr.modes:
        node = task.nodes.get(m.node)
        rows.append({
            "node": m.node, "subtask": node.subtask if node is not None else None, "mode": m.mode, "n": m.n,
            "observed": m.observed, "cost": _f(m.cost),
            "cost_ci": [_f(x) for x in m.cost_ci] if m.cost_ci else None,
            "groups": [{"outcomes": [{"to": o.to, "k": o.k, "p": _f(o.p), "p_ci": [_f(x) for x in o.p_ci]} for o in g],
                        "failure_cost": _f(m.failure_cost[i]) if i < len(m.failure_cost) else None}
                       for i, g in enumerate(m.groups)],
        })
    return rows


def _caught(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = fn(*args, **kwargs)
    return out, [str(w.message) for w in caught]


def fit_view(store, task: Task, where: Mapping[str, Any], *, attribution: str = "local") -> dict[str, Any]:
    """Fitted ``p`` (Beta credible intervals) and ``cost`` (bootstrap intervals) of every mode."""
    from vaplan.data import fit

    check_choice(attribution, "attribution", ("local", "thesis"), place="attribution")
    table = _events(store, where, task)
    fr, warn = _caught(fit, task, table, attribution=attribution, n_boot=300)
    return {"attribution": attribution, "events": table.num_rows, "modes": _mode_rows(fr),
            "warnings": list(fr.warnings) + warn}


def operator_plans(store, task: Task, where: Mapping[str, Any]) -> dict[str, Any]:
    """Per operator: the task fitted to that operator's trials, its optimal VAP+ level and plan."""
    from vaplan.data import fit_groups

    table = _events(store, {k: v for k, v in where.items() if k != "operator"}, task)
    groups, warn = _caught(fit_groups, task, table, by=["operator"], n_boot=100)
    rows = []
    for name, fr in groups.items():
        ladder = vaplan.levels(fr.task)
        best = ladder.levels[ladder.optimal_level]
        label = fr.label if hasattr(fr, "label") else name
        rows.append({"group": name, "label": label if name != "all" else "all operators",
                     "events": fr.events, "optimal_level": ladder.optimal_level,
                     "autonomous": list(best.autonomous), "expected_cost": _f(best.expected_cost),
                     "manual_cost": _f(ladder.levels[0].expected_cost),
                     "autonomous_cost": _f(ladder.levels[-1].expected_cost),
                     "costs": [_f(lv.expected_cost) for lv in ladder.levels]})
    return {"operators": rows, "subtasks": list(task.switchable), "warnings": warn}


def compare_view(store, task: Task, where: Mapping[str, Any], *, by: str = "trial_index",
                 refit: bool = False) -> dict[str, Any]:
    """Predicted vs measured mean trial cost per level, one column pair per value of ``by``
    (thesis Table 6.3: levels down, Pred./Meas. per trial across, an Av. Error row).

    ``refit=True`` predicts each column from the task fitted to that column's events (as the thesis
    did per trial); otherwise from the loaded task.
    """
    from vaplan.data import compare, fit

    check_choice(by, "by", GROUP_KEYS, place="by")
    import pyarrow.compute as pc

    table = _events(store, where, task)
    warn: list[str] = []
    groups = []
    if table.num_rows:
        values = sorted({v for v in table.column(by).to_pylist() if v is not None}, key=lambda v: (str(type(v)), v))
        for v in values[:24]:
            sub = table.filter(pc.equal(table.column(by), v))
            t = task
            if refit:
                fr, w = _caught(fit, task, sub, n_boot=50, warn=False)
                t = fr.task
                warn += w
            res, w = _caught(compare, t, sub)
            warn += w
            if not res.levels:
                continue
            groups.append({"key": v, "label": f"{by.replace('_', ' ')} {v}" if by == "trial_index" else str(v or "(none)"),
                           "levels": [{"level": lv.level, "predicted": _f(lv.predicted), "measured": _f(lv.measured),
                                       "n": lv.n, "stderr": _f(lv.stderr)} for lv in res.levels],
                           "average_error": _f(res.average_error)})
    levels = sorted({lv["level"] for g in groups for lv in g["levels"]})
    return {"by": by, "refit": refit, "groups": groups, "levels": levels, "units": task.units,
            "warnings": sorted(set(warn))}
