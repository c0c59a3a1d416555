"""The thesis' Ch. 6 experiment (and the Ch. 2 VAP experiment) end to end in the simulated cell.

:func:`run_experiment` for one condition:

1. **data**: each of ``M`` simulated operators does ``N`` rounds of an autonomous-only trial, a
   manual-only trial and an "operator selects" trial (P3 manual, P1 autonomous, the rest manual:
   the only way a manual P3 is reached, since P3 precedes only an autonomous P1, section 6.1), each
   round in both P2/P4 orders at the same trial index (so every node is fitted over the operators'
   whole learning curve, as the levels run it), all through the real executive into the trial
   store (``DIR/trials.db``);
2. **fit** (:func:`vaplan.data.fit`, local attribution), then per subtask and mode the nodes that
   label the same module (P2/P4 before or after each other) are pooled, n-weighted (Tables 6.1/6.2
   give one number per module); the same data fitted under the thesis' counting
   (``attribution="thesis"``: a hard fault charges every module run before it in its trial, a
   manual re-try is a failure) gives Table 6.2 as the thesis counts (``thesis_counting``), and the
   learning analysis (section 6.2, Figs. 6.3/6.4) fits after each data round, from that round's
   trials and from every round so far (``learning``, ``learning_stable_from``: the round from which
   the VAP+ choice no longer changes);
3. **plan**: the VAP+ ladder (Alg. 3.1) and the optimum of the fitted task;
4. **validate**: every level's plan run ``N`` times by each operator;

Every trial of steps 1 and 4 runs until it *finishes* (section 6.2's hard fault: the arm goes back to
the imaging pose, then the pick starts again): a fault continues at the skeleton's ``home`` node,
whose execution is the simulated return to the imaging pose and is timed like any module, so the
measured cost of a trial is its time to finish and nothing assumed is charged to it; the fit
prices ``home`` from those times. After the return the workspace is laid out again (a new layout of
the condition, as an experimenter resets the items after a hard fault), so restarted picks are
independent attempts, the assumption of the geometric restart the model makes. A trial that reaches :data:`MAX_RESTARTS` failures ends as an
abort (counted in the summary's ``capped``).

5. **compare** (:func:`vaplan.data.compare`): predicted vs measured per level, Tables 6.3/6.4; beside
   the time to finish, each level's *first pass* in the thesis' measure (its Ch. 6 trials end at the
   first grasp outcome or hard fault: "a success is registered, otherwise a failure, and the
   trial is complete"): the measured time to the end of the first pass and the share that picked,
   against the fitted task's one-pass prediction (:func:`vaplan.sim.phases.one_pass`);
6. **Ch. 2**: the chain form of the task under VAP (Alg. 2.1) with fixed A_L (Tables 2.1, 2.2)
   against operators choosing A_L between trials by the observed rule (Table 2.3; see
   :class:`LoseShiftOperator`).

Writes ``DIR/summary.json``, ``DIR/report.html`` (curves as inline SVG), ``DIR/fitted.yaml``.
Trials run on :mod:`vaplan.parallel`'s worker processes (:class:`vaplan.sim.TrialRunner`; each
builds its own MuJoCo renderer), the results written by the parent.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from vaplan._checks import check_int
from vaplan.errors import InputError
from vaplan.sim.phases import (
    LEARNING_WINDOWS,
    ExperimentResult,
    first_pass,
    fit_and_validate,
    learning,
    learning_stable_from,
    mean,
    one_pass,
    pool_by_subtask,
    print_progress,
    stable_from,
    thesis_counting,
    trial_outcomes,
    variance,
    write_summary,
)
from vaplan.sim.picking.pick_world import REALISM, Realism
from vaplan.sim.trial_runner import TrialBatch, TrialRunner, events_of, open_run

__all__ = ["run_experiment", "ExperimentResult", "pool_by_subtask", "LoseShiftOperator", "FAILURE_COST",
           "MAX_RESTARTS", "PickingBatch", "print_progress", "learning", "stable_from", "LEARNING_WINDOWS",
           "autonomous_modules"]

#: The Ch. 2 chain's flat failure cost (its trials end at a fault; Tables 2.1-2.3 count them).
FAILURE_COST = 10.0
#: Failure transitions (restarts) allowed per trial before it ends as an abort (``--max-restarts``).
MAX_RESTARTS = 10
#: An operator re-attempts a subtask at most this often; the next re-attempt is a hard fault.
MAX_RETRIES = 3
_AUTO_ALL = ("P1", "P2", "P3", "P4", "P5")


class LoseShiftOperator:
    """The Ch. 2 operators' A_L rule as we read section 2.5.2-2.5.3: start at full autonomy; after
    a trial that ended in a fault of an *autonomous* module, hand one more subtask to the human
    (A_L - 1: "the most-failing autonomous modules are replaced with manual operation"); after a
    fault of a *manual* module, give one back (A_L + 1); after a success, stay (win-stay,
    lose-shift). A_L is changed between trials only (``autonomy_level`` answers before the first
    subtask of a trial)."""

    def __init__(self, maximum: int) -> None:
        self.maximum = maximum
        self.a_l = maximum
        self.pending: int | None = None

    def after(self, fault_mode: str | None) -> None:
        if fault_mode == "autonomous":
            self.a_l = max(0, self.a_l - 1)
        elif fault_mode == "manual":
            self.a_l = min(self.maximum, self.a_l + 1)
        self.pending = self.a_l


def _make_rule_interface(rule: LoseShiftOperator):
    from vaplan.runtime import OperatorInterface

    class _Rule(OperatorInterface):
        def autonomy_level(self, current, *, maximum, subtask=None):
            if rule.pending is not None:
                v, rule.pending = rule.pending, None
                return v
            return None

    return _Rule()


@dataclass
class PickingBatch(TrialBatch):
    """A job of the picking experiment: trials of one phase in the cell of ``condition``.

    Attributes
    ----------
    rule : bool
        One operator choosing A_L between their trials (:class:`LoseShiftOperator`, Ch. 2).
    """

    rule: bool = False
    max_retries: int = MAX_RETRIES
    max_failures: int = MAX_RESTARTS
    realism: Realism = REALISM
    specified: bool = True

    def provider(self, task):
        from vaplan.sim.picking.pick_modules import CellModules
        from vaplan.sim.picking.pick_operators import make_cell_operators

        ops = {o.name: o for o in make_cell_operators(self.operators, seed=self.seed)}
        return CellModules(self.condition or "uncluttered", seed=self.seed, operators=ops, realism=self.realism,
                           specified=self.specified)

    def _policy(self, task):
        if not self.rule:
            return super().policy(task)
        import vaplan
        from vaplan.runtime import VapThreshold

        k = len(vaplan.vap(task).ranking)
        self._rule = LoseShiftOperator(k)
        return VapThreshold(k)

    def operator_interface(self, task):
        return _make_rule_interface(self._rule) if self.rule else None

    def policy(self, task):
        self._goals = frozenset(n for n, node in task.nodes.items() if node.is_goal)
        return self._policy(task)

    def result(self, provider, trial, run, events):
        out = super().result(provider, trial, run, events)
        out["first_pass"], out["first_pass_success"] = first_pass(events, self._goals)
        out["fault_at"] = [f"{e.get('subtask')}: {e['reason']}" for e in events
                           if e["result"] == "fault" and e.get("reason")]
        last = events[-1] if events else None
        fault_mode = last["mode"] if last is not None and run.result in ("fault", "aborted") else None
        out.update(a_l=self._a_l, fault_mode=fault_mode, fault_subtask=last["subtask"] if fault_mode else None,
                   fault_reason=last["reason"] if fault_mode else None)
        if self.rule:
            self._rule.after(fault_mode)
        return out

    def before_trial(self, provider, trial):
        self._a_l = self._rule.a_l if self.rule else None


def _order_variant(task, first: str):
    """The skeleton with the other P2/P4 order made expensive, so the executive takes ``first``."""
    other = "height_first" if first == "roll_first" else "roll_first"
    return task.with_values({f"nodes.{other}.{m}.cost": 1000.0 for m in task.nodes[other].modes})


def _chain_with(chain, pooled: dict[tuple[str, str], dict]):
    values = {}
    for nid, node in chain.nodes.items():
        if node.kind != "assignable":
            continue
        for mode in node.modes:
            got = pooled.get((node.subtask, mode))
            if got is not None:
                values[f"nodes.{nid}.{mode}.cost"] = round(max(got["cost"], 0.0), 6)
                values[f"nodes.{nid}.{mode}.next[0].p"] = round(min(max(got["p"], 1e-6), 1.0), 6)
    return chain.with_values(values) if values else chain


def run_experiment(condition: str, *, operators: int, trials: int, out: str | os.PathLike, seed: int = 0,
                   workers: int | None = None, progress: Callable[[str, int, int], None] | None = None,
                   chapter2: bool = True, max_restarts: int = MAX_RESTARTS) -> ExperimentResult:
    """Run the Ch. 6 (and Ch. 2) experiment for ``condition`` (see the module docstring).

    Parameters
    ----------
    condition : {"uncluttered", "cluttered"}
        The cell's condition.
    operators : int
        Simulated operators M >= 1 (:func:`vaplan.sim.picking.make_cell_operators`).
    trials : int
        N >= 1 trials per operator in each phase (data rounds, each in both P2/P4 orders; each level;
        each A_L).
    out : path
        Output directory (created).
    seed : int, default 0
        The experiment's seed.
    workers : int or None
        Worker processes (>= 1; default ``min(2, CPUs)``).
    progress : callable, optional
        ``progress(label, done, total)``.
    chapter2 : bool, default True
        Also run the Ch. 2 VAP experiment.
    max_restarts : int
        Restarts (failure transitions) per trial before it ends as an abort (>= 0).

    Returns
    -------
    ExperimentResult
    """
    from vaplan.sim.picking.pick_world import CONDITIONS

    if condition not in CONDITIONS:
        raise InputError(f"unknown condition {condition!r}; expected uncluttered or cluttered", place="--condition")
    operators = check_int(operators, "operators", low=1, place="--operators")
    trials = check_int(trials, "trials", low=1, place="--trials")
    max_restarts = check_int(max_restarts, "max_restarts", low=0, place="--max-restarts")
    workers = check_int(workers, "workers", low=1, allow_none=True, place="--workers")
    from vaplan.sim.picking import skeleton

    out, rec = open_run(out)
    t_start = time.perf_counter()
    store = rec.forward
    workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))
    batch = PickingBatch(seed=seed, operators=operators, condition=condition, max_failures=max_restarts)
    runner = TrialRunner(rec, batch=batch, workers=workers, progress=progress, chunk=8)
    ops = [f"op{i + 1}" for i in range(operators)]

    def ids(prefix):
        return [(f"{prefix}-{op}-{k:03d}", op, k) for k in range(1, trials + 1) for op in ops]

    summary = _phases(runner, store, skeleton(), ids, condition=condition, operators=operators, trials=trials,
                      seed=seed, out=out, chapter2=chapter2)
    seconds = time.perf_counter() - t_start
    summary["timing"] = {"wall_seconds": seconds, "worker_seconds": runner.wall, "sim_seconds": runner.sim_seconds,
                         "real_time_factor": runner.sim_seconds / runner.wall if runner.wall > 0 else None,
                         "frames": runner.frames, "workers": workers}
    write_summary(summary, out)
    from vaplan.sim.picking.pick_report import write_report

    write_report(summary, os.path.join(out, "report.html"))
    rec.close()
    if store is not None and hasattr(store, "close"):
        store.close()
    return ExperimentResult(summary, out, seconds, runner.sim_seconds)


def autonomous_modules(condition: str, *, trials: int, out: str | os.PathLike, seed: int = 0,
                       workers: int | None = None, max_restarts: int = MAX_RESTARTS,
                       realism: Realism = REALISM, specified: bool = True,
                       progress: Callable[[str, int, int], None] | None = None) -> dict:
    """The robot alone: ``trials`` autonomous-only trials of ``condition`` (half P2 first, half P4
    first), each run to the finish, and its module table (Table 6.2's autonomous columns) under both
    counting rules.

    Parameters
    ----------
    condition : {"uncluttered", "cluttered"}
        The cell's condition.
    trials : int
        Trials (>= 1); trial ``k`` of order ``o`` has the id ``auto-<o>-op1-<k>``.
    out : path
        Output directory (``trials.db``).
    seed : int, default 0
        The experiment's seed (layouts, targets and sensor noise derive from it and the trial id).
    workers : int or None
        Worker processes (default ``min(2, CPUs)``).
    max_restarts : int
        Restarts per trial before it ends as an abort.
    realism : Realism
        The world's sources of failure (:data:`~vaplan.sim.picking.pick_world.REALISM`).
    specified : bool, default True
        Each trial asks for one item (:class:`~vaplan.sim.picking.CellModules`).
    progress : callable, optional
        ``progress(label, done, total)``.

    Returns
    -------
    dict
        ``condition``, ``trials``, ``local`` and ``thesis`` (each ``autonomous_success``,
        ``autonomous_time`` and ``module_n`` per subtask), ``faults`` (hard faults, ``"subtask: reason"``),
        ``passes`` (pick attempts) and ``first_pass_success``.
    """
    from vaplan.sim.phases import fit_modules
    from vaplan.sim.picking import skeleton
    from vaplan.sim.picking.pick_world import CONDITIONS

    if condition not in CONDITIONS:
        raise InputError(f"unknown condition {condition!r}; expected uncluttered or cluttered", place="--condition")
    trials = check_int(trials, "trials", low=1, place="--trials")
    out, rec = open_run(out)
    workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))
    batch = PickingBatch(seed=seed, operators=1, condition=condition, max_failures=max_restarts, realism=realism,
                         specified=specified)
    runner = TrialRunner(rec, batch=batch, workers=workers, progress=progress, chunk=8)
    sk = skeleton()
    results = []
    for order, tag, k in (("roll_first", "p2first", (trials + 1) // 2), ("height_first", "p4first", trials // 2)):
        if k:
            results += runner.run(f"autonomous-only ({order.replace('_', ' ')})", _order_variant(sk, order),
                                  ("plan", _AUTO_ALL), [(f"auto-{tag}-op1-{i:03d}", "op1", i) for i in range(1, k + 1)])
    events = events_of(rec.forward, "auto-")
    table = {}
    for rule in ("local", "thesis"):
        _, _, t = fit_modules(sk, events, attribution=rule)
        table[rule] = {key: t[key] for key in ("autonomous_success", "autonomous_time") if key in t}
        table[rule]["module_n"] = {k.split("/")[0]: v for k, v in t.get("module_n", {}).items()
                                   if k.endswith("/autonomous")}
    faults = Counter(x for r in results for x in r["fault_at"])
    rec.close()
    return {"condition": condition, "trials": trials, "seed": seed, **table,
            "faults": dict(sorted(faults.items())),
            "passes": sum(1 + r["restarts"] for r in results),
            "first_pass_success": mean([float(r["first_pass_success"]) for r in results]),
            "capped": sum(r["result"] == "aborted" for r in results),
            "sim_seconds": runner.sim_seconds, "worker_seconds": runner.wall}


def _phases(runner, store, sk, ids, *, condition, operators, trials, seed, out, chapter2) -> dict:
    import vaplan
    from vaplan.sim.picking import chain_skeleton

    # (1) autonomous-only, manual-only and operator-selects trials, every round in both orders (P2
    # first, P4 first: the executive follows the cheaper order; a variant of the skeleton makes the
    # other order expensive, so every node is observed -- the events are the cell's own). Both
    # orders are run at every trial index of every operator, as each level runs them, so the nodes
    # of either order are fitted over the operators' whole learning curve.
    def both_orders(label, plan, prefix):
        rs = []
        for order, tag in (("roll_first", "p2first"), ("height_first", "p4first")):
            rs += runner.run(f"{label} ({order.replace('_', ' ')})", _order_variant(sk, order), ("plan", plan),
                             ids(f"{prefix}-{tag}"))
        return rs

    r_auto = both_orders("autonomous-only", _AUTO_ALL, "data-auto")
    r_man = both_orders("manual-only", (), "data-manual")
    r_sel = both_orders("operator-selects", ("P1",), "data-select")
    # (2)-(5) fit, ladder and optimum, every level's plan, predicted vs measured
    v = fit_and_validate(runner, store, sk, events_of(store, "data-"), ids, fitted_path=os.path.join(out, "fitted.yaml"),
                         header=f"Fitted from the simulated cell, condition {condition}, M={operators}, N={trials}")
    level_results = v.level_results
    summary = {"condition": condition, **v.summary(sk, placeholders=True, rows=_first_pass_rows(v))}
    summary["first_pass_average_error"] = _average_error([(r["predicted_first_pass"], r["first_pass"])
                                                          for r in summary["levels"]])
    summary["thesis_counting"] = thesis_counting(sk, events_of(store, "data-"), placeholders=True)
    summary["learning"] = learning(sk, events_of(store, "data-"), trials)
    summary["learning_stable_from"] = learning_stable_from(summary["learning"])
    summary.update({
        "operators": operators,
        "trials": trials,
        "seed": seed,
        "data_trials": {"autonomous": _outcomes(r_auto), "manual": _outcomes(r_man), "operator_selects": _outcomes(r_sel)},
        "faults": dict(Counter(x for rs in (r_auto, r_man, r_sel) for r in rs for x in r["faults"])),
        "restarts": {"data": sum(r["restarts"] for rs in (r_auto, r_man, r_sel) for r in rs),
                     "levels": sum(r["restarts"] for rs in level_results.values() for r in rs)},
        "capped": sum(r["result"] == "aborted" for rs in (r_auto, r_man, r_sel, *level_results.values()) for r in rs),
        "home_time": _home_time(v.fitted),
    })
    # (6) Chapter 2: VAP with fixed A_L vs operators choosing A_L
    if chapter2:
        chain = _chain_with(chain_skeleton(), v.pooled)
        vap = vaplan.vap(chain)
        k = len(vap.ranking)
        fixed = {}
        for a_l in range(k, -1, -1):
            fixed[a_l] = runner.run(f"VAP A_L={a_l}", chain, ("vap", a_l), ids(f"vap{a_l}"))
        chosen = runner.run("VAP operator-chosen A_L", chain, ("vap", k), ids("vapop"), per_operator=True, rule=True)
        summary["chapter2"] = _chapter2(vap, fixed, chosen)
    return summary


def _first_pass_rows(v) -> list[dict]:
    """The ``levels`` rows with the thesis' measure beside time to finish: the measured first pass
    (``first_pass``: mean time to the first grasp outcome or hard fault; ``first_pass_success``:
    the share of passes that picked) and what the fitted task predicts for one pass
    (``predicted_first_pass``, ``predicted_first_pass_success``: :func:`~vaplan.sim.phases.one_pass`)."""
    import vaplan

    single = one_pass(v.fitted)
    rows = []
    for r in v.rows():
        rs = v.level_results[r["level"]]
        pred = vaplan.expected_cost(single, r["autonomous"])
        rows.append({**r, "first_pass": mean([x["first_pass"] for x in rs]),
                     "first_pass_success": mean([float(x["first_pass_success"]) for x in rs]),
                     "predicted_first_pass": pred.expected_cost,
                     "predicted_first_pass_success": pred.success_probability})
    return rows


def _average_error(pairs: list[tuple[float | None, float | None]]) -> float | None:
    """The mean relative error (measured - predicted) / measured over the pairs with a measured
    value (as :func:`vaplan.data.compare`'s ``average_error``)."""
    errs = [(m - p) / m for p, m in pairs if p is not None and m]
    return mean(errs)


def _home_time(task) -> float | None:
    """The fitted cost of the return to the imaging pose (None without a ``home`` node)."""
    node = task.nodes.get("home")
    return None if node is None else float(next(iter(node.modes.values())).cost)


def _outcomes(rs: list[dict]) -> dict:
    return {**trial_outcomes(rs),
            "first_attempt_success": sum(r["result"] == "success" and r["restarts"] == 0 for r in rs)}


def _chapter2(vap, fixed: dict[int, list[dict]], chosen: list[dict]) -> dict:
    """Tables 2.1-2.3: completion time mean (variance) and failure rate per fixed A_L; the
    operator-chosen run's faults, time per item and favoured A_L."""
    t21, t22 = {}, {}
    for a_l, rs in sorted(fixed.items()):
        costs = [r["cost"] for r in rs]
        t21[a_l] = {"mean": mean(costs), "variance": variance(costs), "n": len(rs)}
        t22[a_l] = sum(r["result"] != "success" for r in rs) / len(rs)
    levels = [r["a_l"] for r in chosen]
    half = levels[len(levels) // 2:] or levels
    fav = Counter(half).most_common()
    favoured = min((a for a, c in fav if c == fav[0][1]), default=None) if fav else None
    costs = [r["cost"] for r in chosen]
    best_fixed = min(t21, key=lambda a: t21[a]["mean"]) if t21 else None
    return {
        "ranking": list(vap.ranking),
        "a_l_meaning": "number of subtasks, in VAP ranking order, run autonomously (Alg. 2.1)",
        "table_2_1": {str(a): v for a, v in t21.items()},
        "table_2_2": {str(a): v for a, v in t22.items()},
        "table_2_3": {"faults": sum(r["result"] != "success" for r in chosen) / len(chosen),
                      "time_per_item": mean(costs), "favoured_a_l": favoured, "n": len(chosen),
                      "a_l_counts": {str(a): c for a, c in sorted(Counter(levels).items())}},
        "best_fixed_a_l": best_fixed,
    }
