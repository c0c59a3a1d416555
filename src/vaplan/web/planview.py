"""What the Plan page shows, as plain data: the level table, the cost curve, the "why" of a cell.

Pure functions of a task and its planner results (thesis Alg. 3.1 ladder, Eq. 3.13-3.15 expected
cost); :class:`TaskEntry` keeps one loaded task and its online planner (``vaplan.analysis``) so a
what-if slider only recomputes what a change touches.
"""

from __future__ import annotations

import math
import threading
import uuid
import warnings
from collections.abc import Mapping
from typing import Any

import vaplan
from vaplan._checks import check_level, reject
from vaplan.engine import compile_task, expected_cost
from vaplan.errors import InputError, PlanError, VaplanError
from vaplan.model import Task

__all__ = [
    "TaskEntry", "plan_view", "why_cell", "parameters_of", "search_parameters", "plan_document",
    "check_changes", "OPTIMUM_AUTO_MAX",
]

#: Above this many switchable subtasks, a task whose subtasks label several nodes (branch and bound)
#: gets its global optimum on request only.
OPTIMUM_AUTO_MAX = 16
#: At most this many what-if changes per request.
MAX_CHANGES = 1000


def _kind(path: str) -> str:
    last = path.rsplit(".", 1)[-1]
    return {"p": "p", "cost": "cost", "failure_cost": "failure_cost"}.get(last, "cost")


def _nice(x: float) -> float:
    """The smallest 1, 2 or 5 times a power of ten that is >= ``x`` (slider ranges)."""
    e = 10 ** math.floor(math.log10(x))
    return next(m * e for m in (1, 2, 5, 10) if m * e >= x)


def _param(path: str, value: float, base: float | None = None) -> dict[str, Any]:
    kind = _kind(path)
    is_outcome_cost = kind == "cost" and ".next[" in path
    if kind == "p":
        lo, hi, step = 0.001, 1.0, 0.001
    else:
        ref = max(abs(base if base is not None else value), abs(value))
        hi = _nice(max(10.0, 3.0 * ref))
        lo, step = 0.0, hi / 1000
    return {"path": path, "value": value, "kind": "outcome_cost" if is_outcome_cost else kind,
            "min": lo, "max": hi, "step": step}


def parameters_of(task: Task, node: str, *, base: Task | None = None) -> list[dict[str, Any]]:
    """The editable parameters of ``node`` (mode costs, outcome ``p`` and costs, failure costs)."""
    prefix = f"nodes.{node}."
    out = []
    for path, value in task.parameters():
        if path.startswith(prefix):
            out.append(_param(path, float(value), float(base.get(path)) if base is not None else None))
    return out


def search_parameters(task: Task, query: str, *, limit: int = 50) -> list[dict[str, Any]]:
    """Parameters whose key path (or node's subtask) contains every word of ``query``."""
    words = [w.lower() for w in query.split() if w]
    out = []
    for path, value in task.parameters():
        node = path.split(".", 2)[1]
        sub = task.nodes[node].subtask or ""
        hay = f"{path} {sub}".lower()
        if all(w in hay for w in words):
            out.append(_param(path, float(value)))
            if len(out) >= limit:
                break
    return out


def check_changes(task: Task, changes: Any) -> dict[str, float]:
    """Validate a what-if ``{path: value}`` mapping from a client (known paths, finite numbers)."""
    if changes is None:
        return {}
    if not isinstance(changes, Mapping):
        reject(changes, "changes", "an object {key path: number}", shown=type(changes).__name__, place="changes")
    if len(changes) > MAX_CHANGES:
        raise InputError(f"at most {MAX_CHANGES} changes per request", place="changes")
    out: dict[str, float] = {}
    for path, value in changes.items():
        if not isinstance(path, str):
            reject(path, "a key path", "text", place="changes")
        shown = path if len(path) <= 120 else path[:120] + "..."
        try:
            task.get(path)
        except (VaplanError, KeyError, IndexError, ValueError, TypeError, AttributeError):
            raise InputError(f"{shown!r} is not a parameter of {task.name!r}", place=f"changes.{shown}") from None
        try:
            number = None if isinstance(value, bool) or not isinstance(value, int | float) else float(value)
        except OverflowError:  # an integer past the float range
            number = math.inf
        if number is None or not math.isfinite(number):
            text = repr(value) if not isinstance(value, int) or abs(value) < 10**40 else "an integer past the float range"
            reject(value, "value", "a finite number", shown=text, place=f"changes.{shown}")
        out[path] = number
    return out


def _cheap_optimum(task: Task) -> bool:
    from vaplan.planners.optimum import repeated_subtasks

    if task.multimode:
        from vaplan.model import choices

        return math.prod(len(v) for v in choices(task).values()) <= OPTIMUM_MODES_MAX

    return not repeated_subtasks(compile_task(task)) or len(task.switchable) <= OPTIMUM_AUTO_MAX


#: On a task with modes of its own the optimum is computed with the plan when there are at most
#: this many plans (the exhaustive search's limit), else on request.
OPTIMUM_MODES_MAX = 4096


def mode_letters(task: Task) -> dict[str, str]:
    """One letter per declared mode for the level table: ``A`` for ``autonomous`` and ``M`` for
    ``manual`` (as on two-mode files), each other mode the first of its words' initials, then of its
    letters, that no earlier mode took (a digit when none is left)."""
    out: dict[str, str] = {}
    taken = {"A"} if "autonomous" in task.modes else set()
    taken |= {"M"} if "manual" in task.modes else set()
    for m in task.modes:
        if m in ("autonomous", "manual"):
            out[m] = m[0].upper()
            continue
        words = [w for w in m.split("_") if w]
        tries = [w[0].upper() for w in words] + [c.upper() for c in m if c.isalpha()]
        letter = next((c for c in tries if c not in taken), None)
        if letter is None:
            letter = next(str(d) for d in range(10) if str(d) not in taken)
        out[m] = letter
        taken.add(letter)
    return out


def _mode_legend(task: Task) -> list[dict[str, Any]]:
    letters = mode_letters(task)
    return [{"mode": m, "letter": letters[m], "degree": d,
             "kind": "A" if d == 1.0 else "M" if d == 0.0 else "X"} for m, d in task.modes.items()]


class TaskEntry:
    """One task the console knows: its id, origin label, base task and online planner.

    ``evaluate(changes)`` applies a full what-if set (relative to the base task) to the planner and
    returns ``(task, levels, optimum_or_None)`` (``need_task=False``: the base task is returned, which
    has the same structure -- saves building the changed task); thread-safe.
    """

    def __init__(self, task: Task, *, origin: str, warnings_: tuple[str, ...] = (), entry_id: str | None = None) -> None:
        self.id = entry_id or uuid.uuid4().hex[:10]
        self.task = task
        self.origin = origin
        self.warnings = warnings_
        self._lock = threading.Lock()
        self._planner: Any = None
        self._applied: dict[str, float] = {}
        self.cheap_optimum = _cheap_optimum(task)
        self._base_opt: Any = None

    def _get_planner(self):
        if self._planner is None:
            from vaplan.runtime.policies import default_planner

            self._planner = default_planner(self.task)
        return self._planner

    def evaluate(self, changes: Mapping[str, float], *, want_optimum: bool | None = None, need_task: bool = True):
        want = self.cheap_optimum if want_optimum is None else want_optimum
        if self.task.multimode:  # several modes: the ladder and the optimum of the changed task
            from vaplan.planners import levels, optimum

            task = self.task.with_values(changes) if changes else self.task
            return task, levels(task), optimum(task) if want else None
        with self._lock:
            planner = self._get_planner()
            delta = {p: v for p, v in changes.items() if self._applied.get(p) != v}
            for p in self._applied:
                if p not in changes:
                    delta[p] = float(self.task.get(p))
            if delta:
                # reset first, then set, so a group's p can move between outcomes in one request
                try:
                    planner.update(delta)
                except PlanError:
                    raise
                for p, v in delta.items():
                    if p in changes:
                        self._applied[p] = v
                    else:
                        self._applied.pop(p, None)
            ladder = planner.levels()
            opt = planner.optimum() if want else None
            task = planner.task if changes and need_task else self.task
        return task, ladder, opt

    def summary(self) -> dict[str, Any]:
        t = self.task
        return {"id": self.id, "name": t.name, "origin": self.origin, "nodes": len(t.nodes),
                "subtasks": len(t.switchable), "units": t.units, "warnings": list(self.warnings)}


def _cost(x) -> float | None:
    """A cost for JSON: a plan that never finishes (E = +inf) is ``None``, never a huge number."""
    return None if x is None or math.isinf(x) or math.isnan(x) else float(x)


def _success(result) -> float | None:
    """P(reach a goal) of a plan, as the planner's result reports it (``None`` if it does not)."""
    sp = getattr(result, "success_probability", None)
    return None if sp is None else float(sp)


def plan_view(task: Task, ladder, opt, *, entry_id: str = "", changes: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The level table (Table 5.2 layout: subtasks down, levels across, cost row) and cost curve.

    Per level ``cost`` is E(start) (``None`` when the plan never finishes: E = +inf), ``finishes``
    says which, and ``success_probability`` is P(reach a goal) under the plan."""
    multi = task.multimode
    if multi:
        from vaplan.model import choices

        ids = list(choices(task))
    else:
        ids = list(task.switchable)
    subs = [{"id": s, "description": task.subtasks.get(s, "")} for s in ids]
    levels = [{"level": lv.level, "switched": lv.switched, "autonomous": list(lv.autonomous),
               "expected_cost": _cost(lv.expected_cost), "finishes": _cost(lv.expected_cost) is not None,
               "success_probability": _success(lv)} for lv in ladder.levels]
    if multi:  # a modes file: each level's mode per subtask, and the legend of the letters
        for row, lv in zip(levels, ladder.levels, strict=True):
            row["modes"] = dict(lv.modes)
    out: dict[str, Any] = {
        "task": entry_id, "name": task.name, "units": task.units, "n_nodes": len(task.nodes),
        "subtasks": subs, "levels": levels, "optimal_level": ladder.optimal_level,
        "convex": bool(ladder.convex), "changes": dict(changes or {}),
        "optimum": None, "optimum_note": None,
    }
    if multi:
        out["modes"] = _mode_legend(task)
    if opt is not None:
        out["optimum"] = {"autonomous": list(opt.autonomous), "expected_cost": _cost(opt.expected_cost), "method": opt.method,
                          "finishes": _cost(opt.expected_cost) is not None,
                          "success_probability": _success(opt),
                          "on_ladder": any(set(lv.autonomous) == set(opt.autonomous) for lv in ladder.levels)}
        if multi:
            out["optimum"]["modes"] = dict(opt.modes)
            out["optimum"]["on_ladder"] = any(dict(lv.modes) == dict(opt.modes) for lv in ladder.levels)
    elif multi:
        out["optimum_note"] = "more plans than the exhaustive search's limit: compute the optimum on request"
    else:
        out["optimum_note"] = (f"{len(task.switchable)} subtasks labelling several nodes: the global optimum "
                               "needs branch and bound; compute it on request")
    return out


def _mode_summary(task: Task, node: str, mode: str) -> dict[str, Any] | None:
    md = task.nodes[node].modes.get(mode)
    if md is None:
        return None
    return {"cost": md.cost,
            "groups": [{"p": g.success_probability, "failure_cost": g.failure_cost,
                        "outcomes": [{"to": o.to, "p": o.p, "cost": o.cost} for o in g.outcomes]} for g in md.groups],
            "p": max(g.success_probability for g in md.groups)}


def why_cell(task: Task, ladder, level: int, subtask: str, *, base: Task | None = None) -> dict[str, Any]:
    """Why a cell of the level table reads A or M: robot vs operator success probability and cost at
    each node of ``subtask``, and the expected cost (Eq. 3.13-3.15) if the cell were switched."""
    level = check_level(level, len(ladder.levels) - 1, place="level")
    if task.multimode:
        return _why_modes(task, ladder, level, subtask, base=base)
    if subtask not in task.switchable:
        raise InputError(f"{subtask!r} is not a switchable subtask of {task.name!r}", place="subtask")
    plan = set(ladder.levels[level].autonomous)
    now_auto = subtask in plan
    other = plan - {subtask} if now_auto else plan | {subtask}
    e_now = ladder.levels[level].expected_cost
    e_other = expected_cost(task, sorted(other)).expected_cost
    nodes = []
    for nid in task.nodes_of[subtask]:
        n = task.nodes[nid]
        if not n.modes:
            continue
        nodes.append({"node": nid, "autonomous": _mode_summary(task, nid, "autonomous"),
                      "manual": _mode_summary(task, nid, "manual"),
                      "params": parameters_of(task, nid, base=base)})
    return {"level": level, "subtask": subtask, "description": task.subtasks.get(subtask, ""),
            "mode": "A" if now_auto else "M", "switch_to": "M" if now_auto else "A",
            "expected_cost": _cost(e_now), "expected_cost_switched": _cost(e_other),
            "delta": _cost(e_other - e_now) if math.isfinite(e_now) and math.isfinite(e_other) else None,
            "nodes": nodes,
            "units": task.units}


def _why_modes(task: Task, ladder, level: int, subtask: str, *, base: Task | None = None) -> dict[str, Any]:
    """:func:`why_cell` on a task with modes of its own: every mode the subtask offers, with E(start)
    if the level's plan ran the subtask in it (the other subtasks as the level has them), and each
    node's offered modes and the mode it runs under each choice (the nearest-degree rule)."""
    from vaplan.model import choices, resolve

    ch = choices(task)
    if subtask not in ch:
        raise InputError(f"{subtask!r} is not a subtask with a choice of modes in {task.name!r}", place="subtask")
    lv = ladder.levels[level]
    plan = dict(lv.modes)
    now = plan[subtask]
    letters = mode_letters(task)
    e_now = lv.expected_cost
    options = []
    for m in ch[subtask]:
        e = e_now if m == now else expected_cost(task, modes={**plan, subtask: m}).expected_cost
        options.append({"mode": m, "letter": letters[m], "degree": task.modes[m], "current": m == now,
                        "expected_cost": _cost(e),
                        "delta": _cost(e - e_now) if math.isfinite(e) and math.isfinite(e_now) else None})
    nodes = []
    for nid in task.nodes_of[subtask]:
        n = task.nodes[nid]
        if not n.modes:
            continue
        nodes.append({"node": nid, "modes": {m: _mode_summary(task, nid, m) for m in n.modes},
                      "runs": {m: resolve(task, n, m) for m in ch[subtask]},
                      "params": parameters_of(task, nid, base=base)})
    return {"level": level, "subtask": subtask, "description": task.subtasks.get(subtask, ""),
            "mode": letters[now], "mode_name": now, "expected_cost": _cost(e_now), "options": options,
            "nodes": nodes, "units": task.units}


def plan_document(task: Task, ladder, opt, *, level: int | None, changes: Mapping[str, float], origin: str) -> dict[str, Any]:
    """The downloadable plan: chosen level (default the optimal one), its autonomous/manual subtasks,
    E(start), the whole ladder and the global optimum, plus the what-if changes it was made under."""
    lv = ladder.optimal_level if level is None else level
    lv = check_level(lv, len(ladder.levels) - 1, place="level")
    chosen = ladder.levels[lv]
    return {
        "format": "vaplan-plan/1", "task": task.name, "origin": origin, "units": task.units,
        "level": lv, "autonomous": list(chosen.autonomous),
        "manual": [s for s in task.switchable if s not in set(chosen.autonomous)],
        **({"modes": dict(chosen.modes)} if task.multimode else {}),
        "expected_cost": _cost(chosen.expected_cost), "success_probability": _success(chosen),
        "optimal_level": ladder.optimal_level,
        "changes": dict(changes), "levels": ladder.to_dict(),
        "optimum": opt.to_dict() if opt is not None else None,
    }


def load_uploaded(text: str, *, name: str, deadline: float | None = None) -> tuple[Task, tuple[str, ...]]:
    """Parse and validate an uploaded task (safe YAML or JSON, by name or content); warnings kept.
    A YAML parse still running at ``deadline`` (:func:`time.monotonic`) stops with an error."""
    fmt = "json" if name.lower().endswith(".json") or text.lstrip().startswith("{") else "yaml"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        task = vaplan.loads_task(text, source=name, fmt=fmt, deadline=deadline)
    vaplan.engine.refuse_never_ending_loops(task, source=name)  # what `vaplan check` refuses
    return task, tuple(str(w.message) for w in caught)
