"""What every simulated cell's experiment does after its data phase, and what its summary holds.

:func:`fit_and_validate` is the thesis' pipeline on the cell's data (Ch. 5/6): fit the skeleton
(:func:`vaplan.data.fit`, local attribution), pool each subtask's modes over the nodes labelling it
(:func:`pool_by_subtask`: Tables 5.1/6.2 give one number per module), the VAP+ ladder (Alg. 3.1)
and the optimum of the fitted task, every level's plan run by every operator, predicted vs
measured (:func:`vaplan.data.compare`). :meth:`Validation.summary` gives the keys every cell's
``summary.json`` starts with; :func:`write_summary`, :func:`print_progress`, :func:`mean`,
:func:`variance` and :func:`trial_outcomes` are the rest both experiments share.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["ExperimentResult", "Validation", "fit_and_validate", "pool_by_subtask", "module_numbers", "mean",
           "variance", "trial_outcomes", "write_summary", "print_progress", "is_dispatch", "MODULE_KEYS",
           "module_table", "fit_modules", "thesis_counting", "ladder_rows", "one_pass", "first_pass", "plan_summary",
           "LEARNING_WINDOWS", "learning", "learning_stable_from", "stable_from"]


@dataclass(frozen=True)
class ExperimentResult:
    """What an experiment measured.

    Attributes
    ----------
    summary : dict
        ``DIR/summary.json``.
    out : str
        The output directory.
    seconds : float
        Wall seconds of the whole run.
    sim_seconds : float
        Simulated physics seconds of its trials.
    """

    summary: dict
    out: str
    seconds: float
    sim_seconds: float = 0.0


def mean(xs) -> float | None:
    """The mean of the values that are not None (None without any).

    Parameters
    ----------
    xs : iterable of float or None

    Returns
    -------
    float or None
    """
    vals = [x for x in xs if x is not None]
    return math.fsum(vals) / len(vals) if vals else None


def variance(xs) -> float | None:
    """The sample variance (0 for one value, None for none).

    Parameters
    ----------
    xs : sequence of float

    Returns
    -------
    float or None
    """
    if len(xs) < 2:
        return 0.0 if xs else None
    m = math.fsum(xs) / len(xs)
    return math.fsum((x - m) ** 2 for x in xs) / (len(xs) - 1)


def trial_outcomes(results: list[dict]) -> dict:
    """Trials, successes and the mean cost of a phase's per-trial results.

    Parameters
    ----------
    results : list of dict
        The phase's results (``result``, ``cost``).

    Returns
    -------
    dict
        ``{"n", "success", "mean_cost"}``.
    """
    return {"n": len(results), "success": sum(r["result"] == "success" for r in results),
            "mean_cost": mean([r["cost"] for r in results])}


def is_dispatch(task, node_id: str, mode: str) -> bool:
    """Whether ``node_id``'s ``mode`` is a zero-cost dispatch into another subtask's node (a module
    that needs another subtask's result first, e.g. the picking cell's autonomous P1 into P3).

    Parameters
    ----------
    task : Task
        The task.
    node_id : str
        The node.
    mode : str
        Its mode.

    Returns
    -------
    bool
    """
    node = task.nodes[node_id]
    md = node.modes[mode]
    if md.cost != 0 or len(md.groups) != 1 or len(md.groups[0].outcomes) != 1:
        return False
    return task.nodes[md.groups[0].outcomes[0].to].subtask not in (None, node.subtask)


def pool_by_subtask(task, fit_result) -> tuple[Any, dict[tuple[str, str], dict]]:
    """Pool the fitted modes of nodes labelling the same subtask and mode (n-weighted success
    probability and cost; single-outcome groups) and write the pooled numbers to the nodes of that
    subtask and mode the data never reached (``n = 0``); observed nodes keep their own fit (a module
    after another module's output is another execution).

    Parameters
    ----------
    task : Task
        The fitted task.
    fit_result : vaplan.data.FitResult
        Its fit.

    Returns
    -------
    tuple of (Task, dict)
        The task and ``{(subtask, mode): {"n", "p", "cost"}}``.
    """
    acc: dict[tuple[str, str], list] = {}
    for mf in fit_result.modes:
        node = task.nodes[mf.node]
        if node.subtask is None or node.kind != "assignable" or mf.n == 0:
            continue
        md = node.modes[mf.mode]
        if md.cost == 0 and len(md.groups[0].outcomes) == 1 and mf.cost == 0:
            continue  # a zero-cost dispatch into another subtask's module
        p = sum(o.p for o in mf.groups[0]) if mf.groups else 0.0
        acc.setdefault((node.subtask, mf.mode), []).append((mf.n, p, mf.cost))
    pooled = {}
    for key, rows in acc.items():
        n = sum(r[0] for r in rows)
        pooled[key] = {"n": n, "p": sum(r[0] * r[1] for r in rows) / n, "cost": sum(r[0] * r[2] for r in rows) / n}
    seen = {(mf.node, mf.mode) for mf in fit_result.modes if mf.n > 0}
    values: dict[str, float] = {}
    for nid, node in task.nodes.items():
        if node.kind != "assignable" or node.subtask is None:
            continue
        for mode, md in node.modes.items():
            if (nid, mode) in seen:
                continue
            got = pooled.get((node.subtask, mode))
            if got is None or is_dispatch(task, nid, mode):
                continue
            if len(md.groups) != 1 or len(md.groups[0].outcomes) != 1:
                continue
            values[f"nodes.{nid}.{mode}.cost"] = round(max(got["cost"], 0.0), 6)
            values[f"nodes.{nid}.{mode}.next[0].p"] = round(min(max(got["p"], 1e-6), 1.0), 6)
    return (task.with_values(values) if values else task), pooled


def module_numbers(task, mode: str, pooled: dict, *, placeholders: bool = False) -> tuple[dict, dict]:
    """Per subtask: the success probability and time of its ``mode`` module, pooled over the nodes
    labelled with it (Tables 5.1/6.2); ``placeholders``: a module the data never ran gets the first
    of its nodes' numbers in ``task`` (the skeleton's placeholder; its ``module_n`` is 0).

    Parameters
    ----------
    task : Task
        The fitted task.
    mode : str
        ``autonomous`` or ``manual``.
    pooled : dict
        :func:`pool_by_subtask`'s pooled numbers.
    placeholders : bool, default False
        Whether unmeasured modules are listed.

    Returns
    -------
    tuple of (dict, dict)
        ``{subtask: probability}``, ``{subtask: seconds}``.
    """
    rate, tm = {}, {}
    for s in task.switchable:
        if (s, mode) in pooled:
            rate[s] = float(pooled[(s, mode)]["p"])
            tm[s] = float(pooled[(s, mode)]["cost"])
            continue
        if not placeholders:
            continue
        for nid, node in task.nodes.items():
            md = node.modes.get(mode)
            if node.subtask != s or md is None or node.kind != "assignable" or is_dispatch(task, nid, mode):
                continue
            rate[s] = float(sum(o.p for o in md.groups[0].outcomes))
            tm[s] = float(md.cost)
            break
    return rate, tm


#: The keys of a module table (Tables 5.1/6.2): per subtask the success probability and time of
#: each mode's module, and the executions each was fitted from (``"P1/autonomous": n``).
MODULE_KEYS = ("autonomous_success", "manual_success", "autonomous_time", "manual_time", "module_n")


def module_table(fitted, pooled: dict, subtasks, *, placeholders: bool = False) -> dict:
    """A fitted task's module table (Tables 5.1/6.2 layout): :data:`MODULE_KEYS`.

    Parameters
    ----------
    fitted : Task
        The fitted task, pooled (:func:`pool_by_subtask`).
    pooled : dict
        :func:`pool_by_subtask`'s pooled numbers.
    subtasks : sequence of str
        The subtasks listed in ``module_n``.
    placeholders : bool, default False
        Unmeasured modules listed with the task's numbers (:func:`module_numbers`).

    Returns
    -------
    dict
    """
    auto_rate, auto_time = module_numbers(fitted, "autonomous", pooled, placeholders=placeholders)
    man_rate, man_time = module_numbers(fitted, "manual", pooled, placeholders=placeholders)
    return {"autonomous_success": auto_rate, "manual_success": man_rate, "autonomous_time": auto_time,
            "manual_time": man_time,
            "module_n": {f"{s}/{m}": pooled.get((s, m), {"n": 0})["n"] for s in subtasks
                         for m in ("autonomous", "manual")}}


def fit_modules(skeleton, events, *, attribution: str = "local", placeholders: bool = False):
    """Fit ``skeleton`` to ``events`` under ``attribution`` and pool it per subtask: the fitted
    task, the pooled numbers and its module table (Tables 5.1/6.2).

    ``attribution="local"`` is vaplan's counting, ``"thesis"`` the thesis' (sections 5.2, 6.2: a
    fault charges every module run before it in its trial, a manual re-try is a failure of its
    module); see :mod:`vaplan.data.fit`.

    Parameters
    ----------
    skeleton : Task
        The cell's task graph.
    events : pyarrow.Table
        The data phase's events.
    attribution : {"local", "thesis"}, default "local"
        The counting rule.
    placeholders : bool, default False
        Unmeasured modules listed with the skeleton's numbers.

    Returns
    -------
    tuple of (Task, dict, dict)
        The pooled fitted task, ``{(subtask, mode): {"n", "p", "cost"}}`` and the module table
        (:data:`MODULE_KEYS`).

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.data import synth
    >>> from vaplan.testing import TOY_TASKS
    >>> task = vaplan.loads_task(TOY_TASKS["chain"])
    >>> events = synth(task, trials=20, seed=1)
    >>> _, _, local = fit_modules(task, events)
    >>> _, _, thesis = fit_modules(task, events, attribution="thesis")
    >>> all(thesis["manual_success"][s] <= local["manual_success"][s] for s in local["manual_success"])
    True
    """
    from vaplan.data import fit

    fr = fit(skeleton, events, attribution=attribution, warn=False)
    fitted, pooled = pool_by_subtask(fr.task, fr)
    return fitted, pooled, module_table(fitted, pooled, skeleton.switchable, placeholders=placeholders)


def ladder_rows(ladder) -> list[dict]:
    """A VAP+ ladder as ``summary.json`` rows: ``level``, ``switched``, ``autonomous``, ``expected_cost``.

    Parameters
    ----------
    ladder : vaplan.planners.Levels

    Returns
    -------
    list of dict
    """
    return [{"level": lv.level, "switched": lv.switched, "autonomous": list(lv.autonomous),
             "expected_cost": lv.expected_cost} for lv in ladder.levels]


def thesis_counting(skeleton, events, *, placeholders: bool = False) -> dict:
    """The data phase fitted under the thesis' counting (``attribution="thesis"``): its module table
    (:data:`MODULE_KEYS`, Tables 5.1/6.2 as the thesis counts) and what VAP+ makes of it
    (:func:`plan_summary`: ``optimal_level``, ``optimum``, ``ladder``; with trials that run to the
    finish, a module charged with every later fault can leave no plan with a finite cost, and
    ``plan_error`` says so).

    Parameters
    ----------
    skeleton : Task
        The cell's task graph.
    events : pyarrow.Table
        The data phase's events.
    placeholders : bool, default False
        Unmeasured modules listed with the skeleton's numbers.

    Returns
    -------
    dict
    """
    fitted, _pooled, table = fit_modules(skeleton, events, attribution="thesis", placeholders=placeholders)
    # a zero-cost dispatch into another subtask's node is routing, not a module: the thesis would
    # not have charged it, so it keeps the skeleton's p (the fit charged it like any row)
    keep = {f"nodes.{nid}.{m}.next[0].p": node.modes[m].groups[0].outcomes[0].p
            for nid, node in skeleton.nodes.items() for m in node.modes if is_dispatch(skeleton, nid, m)}
    if keep:
        fitted = fitted.with_values(keep)
    return {"attribution": "thesis", **table, **plan_summary(fitted)}


def plan_summary(fitted) -> dict:
    """What VAP+ makes of a fitted task: ``optimal_level``, ``optimum`` and ``ladder``, or, when no
    plan of it can be priced (a fit whose loops almost never let a trial finish: the expected cost
    exceeds double precision), those keys None and ``plan_error`` saying why.

    Parameters
    ----------
    fitted : Task

    Returns
    -------
    dict
    """
    import vaplan
    from vaplan.errors import PlanError

    try:
        ladder = vaplan.levels(fitted)
        best = vaplan.optimum(fitted)
    except PlanError as exc:
        return {"optimal_level": None, "optimum": None, "ladder": None, "plan_error": str(exc)}
    return {"optimal_level": ladder.optimal_level,
            "optimum": {"autonomous": list(best.autonomous), "expected_cost": best.expected_cost},
            "ladder": ladder_rows(ladder)}


def one_pass(task):
    """``task`` with every failure ending the task where it happens, at no cost: its expected cost
    is the expected time of one pass (up to the first outcome of the last module or the first
    fault, as the thesis' Ch. 6 trials end, section 6.2) and its P(goal) the pass' success
    probability.

    Parameters
    ----------
    task : Task

    Returns
    -------
    Task

    Examples
    --------
    >>> import vaplan
    >>> t = vaplan.parse_task({"format": "vaplan/1", "name": "retry", "start": "a", "subtasks": {"A": "a"}, "nodes": {
    ...     "a": {"subtask": "A", "manual": {"cost": 2, "next": [{"to": "G", "p": 0.5}], "failure_to": "a"}},
    ...     "G": {"goal": True}}})
    >>> vaplan.expected_cost(t).expected_cost, vaplan.expected_cost(one_pass(t)).expected_cost
    (4.0, 2.0)
    """
    from dataclasses import replace
    from types import MappingProxyType

    from vaplan.model import parse_task, task_to_dict

    nodes = {}
    for nid, node in task.nodes.items():
        modes = {m: replace(md, groups=tuple(replace(g, failure_to=None, failure_cost=0.0) for g in md.groups))
                 for m, md in node.modes.items()}
        nodes[nid] = replace(node, modes=MappingProxyType(modes))
    return parse_task(task_to_dict(replace(task, nodes=MappingProxyType(nodes))), source=task.source or
                      "<one pass>", warn=False)


def first_pass(events: list[dict], goals) -> tuple[float, bool]:
    """The first pass of a trial's events (in order): its time, from the first execution's start
    to the end of the first fault or of the first success into a goal in ``goals``, and whether it
    reached the goal (the thesis' Ch. 6 trial, section 6.2: it ends at the first grasp outcome or
    hard fault; a re-try stays in the pass).

    Parameters
    ----------
    events : list of dict
        The trial's events (``start``, ``end``, ``result``, ``next_node``).
    goals : collection of str
        The task's goal nodes.

    Returns
    -------
    tuple of (float, bool)

    Examples
    --------
    >>> ev = [{"start": 0, "end": 2, "result": "retry", "next_node": ""},
    ...       {"start": 2, "end": 5, "result": "fault", "next_node": ""},
    ...       {"start": 5, "end": 6, "result": "success", "next_node": "G"}]
    >>> first_pass(ev, {"G"}), first_pass(ev[2:], {"G"})
    ((5.0, False), (1.0, True))
    """
    if not events:
        return 0.0, False
    t0 = float(events[0]["start"])
    for e in events:
        if e["result"] == "fault":
            return float(e["end"]) - t0, False
        if e["result"] == "success" and e.get("next_node") in goals:
            return float(e["end"]) - t0, True
    return float(events[-1]["end"]) - t0, False


#: The data of a learning round: that round's trials only (the thesis' per-trial columns, Tables
#: 6.1-6.4) or every round up to it.
LEARNING_WINDOWS = ("this_round", "cumulative")


def learning(sk, events, rounds: int) -> list[dict]:
    """Ch. 6's learning analysis (section 6.2, Tables 6.1-6.4, Figs. 6.3/6.4): the data phase fitted
    after each round ``k = 1..rounds`` (trial index k of every operator), from round k's trials
    alone (``this_round``) and from rounds 1..k (``cumulative``), each with its module table
    (:data:`~vaplan.sim.phases.MODULE_KEYS`), the VAP+ ladder's predicted cost per level
    (``predicted``), its optimal level and that level's autonomous subtasks (``choice``).

    Parameters
    ----------
    sk : Task
        The skeleton.
    events : pyarrow.Table
        The data phase's events.
    rounds : int
        The rounds (trials per operator).

    Returns
    -------
    list of dict
        One entry per round: ``round``, ``trials`` (data trials in the round), one dict per
        window of :data:`LEARNING_WINDOWS` (vaplan's counting, ``attribution="local"``) and
        ``thesis_counting``, the same windows fitted under the thesis' counting
        (``attribution="thesis"``, :func:`~vaplan.sim.phases.thesis_counting`).
    """
    import pyarrow.compute as pc

    idx = events.column("trial_index")
    out = []
    for k in range(1, rounds + 1):
        entry: dict = {"round": k, "thesis_counting": {}}
        for window, sel in (("this_round", pc.equal(idx, k)), ("cumulative", pc.less_equal(idx, k))):
            ev = events.filter(sel)
            if window == "this_round":
                entry["trials"] = len(set(ev.column("trial_id").to_pylist()))
            entry[window] = _round_fit(sk, ev, "local")
            entry["thesis_counting"][window] = _round_fit(sk, ev, "thesis")
        out.append(entry)
    return out


def _round_fit(sk, ev, attribution: str) -> dict:
    """One learning round's fit under ``attribution``: the module table, the optimal level, its
    choice and the ladder's predicted costs."""
    if attribution == "thesis":
        got = thesis_counting(sk, ev, placeholders=True)
    else:
        fitted, _pooled, table = fit_modules(sk, ev, placeholders=True)
        got = {**table, **plan_summary(fitted)}
    ladder = got.get("ladder")
    fit = {**{k: got[k] for k in MODULE_KEYS}, "optimal_level": got.get("optimal_level"),
           "choice": None if ladder is None else ladder[got["optimal_level"]]["autonomous"],
           "predicted": None if ladder is None else [lv["expected_cost"] for lv in ladder]}
    if "plan_error" in got:
        fit["plan_error"] = got["plan_error"]
    return fit


def learning_stable_from(rounds: list[dict]) -> dict:
    """Per window of :data:`LEARNING_WINDOWS`, and the same under ``thesis_counting``, the round
    from which :func:`learning`'s choice no longer changes (:func:`stable_from`).

    Parameters
    ----------
    rounds : list of dict
        :func:`learning`'s entries.

    Returns
    -------
    dict
    """
    return {**{w: stable_from([e[w]["choice"] for e in rounds]) for w in LEARNING_WINDOWS},
            "thesis_counting": {w: stable_from([e["thesis_counting"][w]["choice"] for e in rounds])
                                for w in LEARNING_WINDOWS}}


def stable_from(choices: list[list[str] | None]) -> int | None:
    """The first round from which the VAP+ choice no longer changes (1-based; None without rounds).

    Parameters
    ----------
    choices : list of (list of str or None)
        Per round, the optimal level's autonomous subtasks (None: no plan could be priced).

    Returns
    -------
    int or None

    Examples
    --------
    >>> stable_from([["P1"], ["P1", "P2"], ["P1"], ["P1"]])
    3
    """
    if not choices:
        return None
    def key(c):
        return None if c is None else sorted(c)

    k = len(choices)
    while k > 1 and key(choices[k - 2]) == key(choices[-1]):
        k -= 1
    return k


@dataclass(frozen=True)
class Validation:
    """The fitted task, its ladder and optimum, and every level's validation trials.

    Attributes
    ----------
    fitted : Task
        The fitted task, pooled (:func:`pool_by_subtask`).
    pooled : dict
        ``{(subtask, mode): {"n", "p", "cost"}}``.
    ladder : vaplan.planners.Levels
        The VAP+ ladder of the fitted task.
    best : vaplan.planners.Optimum
        Its optimum.
    level_results : dict of int to list of dict
        The per-trial results of each level.
    comparison : vaplan.data.Comparison
        Predicted vs measured per level.
    """

    fitted: Any
    pooled: dict
    ladder: Any
    best: Any
    level_results: dict
    comparison: Any = field(repr=False)

    def rows(self) -> list[dict]:
        """Per level: ``level``, ``predicted``, ``measured``, ``n``, ``stderr``, ``autonomous``."""
        return [{"level": r.level, "predicted": r.predicted, "measured": r.measured, "n": r.n, "stderr": r.stderr,
                 "autonomous": list(self.ladder.levels[r.level].autonomous)} for r in self.comparison.levels]

    def summary(self, skeleton, *, placeholders: bool = False, rows: list[dict] | None = None) -> dict:
        """The keys every cell's ``summary.json`` has: ``optimal_level``, ``levels``,
        ``average_error``, ``autonomous_success``, ``manual_success``, ``autonomous_time``,
        ``manual_time``, ``module_n``, ``optimum``, ``ladder``.

        Parameters
        ----------
        skeleton : Task
            The cell's skeleton (its subtasks).
        placeholders : bool, default False
            Unmeasured modules listed with the skeleton's numbers (:func:`module_numbers`).
        rows : list of dict, optional
            The ``levels`` rows (default :meth:`rows`).

        Returns
        -------
        dict
        """
        return {
            "optimal_level": self.ladder.optimal_level,
            "levels": self.rows() if rows is None else rows,
            "average_error": self.comparison.average_error,
            **module_table(self.fitted, self.pooled, skeleton.switchable, placeholders=placeholders),
            "optimum": {"autonomous": list(self.best.autonomous), "expected_cost": self.best.expected_cost},
            "ladder": ladder_rows(self.ladder),
        }


def fit_and_validate(runner, store, skeleton, data_events, ids: Callable[[str], list], *, prefix: str = "",
                     label: str = "", fitted_path: str | None = None, header: str = "") -> Validation:
    """Fit ``skeleton`` to ``data_events``, pool, plan, and run every level's plan.

    Parameters
    ----------
    runner : TrialRunner
        The experiment's runner.
    store : vaplan.data.TrialStore
        The experiment's store (the level trials' events are read back from it).
    skeleton : Task
        The cell's task graph.
    data_events : pyarrow.Table
        The data phase's events.
    ids : callable
        ``ids(name)``: the phase's trials ``[(trial_id, operator, trial_index)]``, the ids
        ``prefix + name + ...``.
    prefix : str, default ""
        The trial-id prefix of this operator set's trials.
    label : str, default ""
        Prepended to the progress labels.
    fitted_path : str, optional
        Where to write the fitted task (YAML).
    header : str, default ""
        Its header comment.

    Returns
    -------
    Validation
    """
    import vaplan
    from vaplan.data import compare
    from vaplan.sim.trial_runner import events_of

    fitted, pooled, _table = fit_modules(skeleton, data_events)
    if fitted_path is not None:
        vaplan.write_task(fitted, fitted_path, header=header)
    ladder = vaplan.levels(fitted)
    best = vaplan.optimum(fitted)
    level_results = {lv.level: runner.run(f"{label}level {lv.level}", fitted, ("level", lv.level),
                                          ids(f"level{lv.level}"))
                     for lv in ladder.levels}
    cmp = compare(fitted, events_of(store, f"{prefix}level"))
    return Validation(fitted, pooled, ladder, best, level_results, cmp)


def write_summary(summary: dict, out: str) -> None:
    """Write ``out/summary.json``.

    Parameters
    ----------
    summary : dict
        The summary.
    out : str
        The output directory.
    """
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2, default=float)


def print_progress(label: str, done: int, total: int, *, stream=None) -> None:
    """A one-line text progress bar on stderr (``\\r``-updated), an experiment's ``progress``.

    Parameters
    ----------
    label : str
        The phase.
    done, total : int
        Trials done, of.
    stream : file, optional
        Where to draw (default stderr).
    """
    stream = stream or sys.stderr
    width = 24
    fill = int(width * done / total) if total else width
    stream.write(f"\r{label:<26} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
    if done >= total:
        stream.write("\n")
    stream.flush()
