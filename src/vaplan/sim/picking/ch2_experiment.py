"""The thesis' Ch. 2 experiment (sections 2.5.1-2.5.3, Tables 2.1-2.3) in the simulated picking cell.

:func:`run_chapter2`, for each scenario of :data:`~vaplan.sim.picking.ch2_worlds.SCENARIOS`:

1. **fixed mode** (Tables 2.1, 2.2): each of ``M`` simulated operators runs ``N`` trials at each of
   the six hand-set levels (:data:`LEVELS`, l.520-531: 1 full autonomy ... 6 the user sets XY and
   yaw). A trial is one pick and ends at its first grasp outcome or at its first hard fault (the
   thesis' failure: the item dropped or not grasped, a collision, the target lost, a wrong object),
   so its time is the completion time of Table 2.1 and a fault makes it a failure of Table 2.2;
   operator re-attempts (soft errors) happen inside it.
2. **VAP's choice**: section 2.2's Steps 1-2 on the fixed-mode trials: the subtasks whose module
   the operator can take over (P3 object identification, P1 XY, P2 yaw) are ranked by the measured
   success of their autonomous module (:func:`vap_ladder`); level ``k`` of that ladder runs the
   ``k`` best-ranked autonomously (Eq. 2.5). Each rung is priced on the skeleton fitted from the
   same trials for one pass (:func:`vaplan.sim.phases.one_pass`: its failure probability, 1 - Eq.
   2.6, and its expected time) and :func:`choose` picks a rung. It is done under both counting
   rules (``local``, ours, and ``thesis``: a fault charged to every module run before it).
3. **operators choose A_L** (Table 2.3): each operator runs ``N`` more trials, choosing the level
   before each one by :func:`choose` over their own trials so far (fixed mode and chosen), the
   thesis' observation (l.2136-2140): "the parameter level which yielded the lowest in-class error
   rate at the highest net speed".

The same rule :func:`choose` applied to Tables 2.1/2.2 gives the fixed-mode optimum. Writes
``DIR/summary.json``, ``DIR/chapter2.png`` (Fig. 2.9's layout) and ``DIR/trials.db``.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from vaplan._checks import check_int
from vaplan.sim.phases import ExperimentResult, fit_modules, mean, one_pass, variance, write_summary
from vaplan.sim.picking.ch2_worlds import SCENARIOS, check_scenarios
from vaplan.sim.trial_runner import TrialBatch, TrialRunner, events_of, open_run

__all__ = ["LEVELS", "LEVEL_NAMES", "OPERATOR_SUBTASKS", "FAILURE_TOLERANCE", "PUBLISHED", "Chapter2Batch",
           "choose", "hand_set_level", "vap_ladder", "run_chapter2"]

#: The six hand-set levels (A_L, l.520-531) as the autonomous subtasks of the cell's skeleton.
#: P4 (height) and P5 (grasp) are always the robot's (the thesis' operator sets only the object,
#: XY and yaw). A manual P1 is the operator centring an item, which the robot then tracks: the
#: object identification (P3) is part of it and is not run.
LEVELS: dict[int, tuple[str, ...]] = {
    1: ("P1", "P2", "P3", "P4", "P5"),
    2: ("P2", "P4", "P5"),
    3: ("P1", "P3", "P4", "P5"),
    4: ("P1", "P2", "P4", "P5"),
    5: ("P1", "P4", "P5"),
    6: ("P4", "P5"),
}
#: Each level's name in the thesis.
LEVEL_NAMES = {1: "Full autonomy", 2: "User sets XY position", 3: "User sets yaw",
               4: "User sets object identification", 5: "User sets object ID and yaw",
               6: "User sets XY position and yaw"}
#: The subtasks the operator can take over, in the thesis' order (object ID, XY, yaw).
OPERATOR_SUBTASKS = ("P3", "P1", "P2")
#: :func:`choose` treats failure rates within this of the lowest as equal (one trial in twenty:
#: the resolution of Table 2.2's percentages).
FAILURE_TOLERANCE = 0.05
#: Tables 2.1-2.3 as published: time mean (variance) per A_L, failure rate per A_L, and Table 2.3.
PUBLISHED = {
    "single": {"time": [32, 58, 56, 55, 56, 61], "variance": [0.6, 2.2, 6.9, 9.5, 6.5, 7.6],
               "failure": [0.10, 0.05, 0.0, 0.05, 0.0, 0.0], "vap_faults": 0.0, "vap_time": 50, "favoured": 3},
    "multi": {"time": [34, 64, 49, 59, 65, 58], "variance": [1.5, 10.9, 5.6, 7.6, 2.6, 7.1],
              "failure": [0.10, 0.10, 0.0, 0.05, 0.0, 0.0], "vap_faults": 0.0, "vap_time": 46, "favoured": 3},
    "cluttered": {"time": [29, 51, 56, 55, 52, 61], "variance": [1.7, 3.1, 3.2, 2.3, 7.9, 6.9],
                  "failure": [0.45, 0.20, 0.10, 0.15, 0.05, 0.05], "vap_faults": 0.05, "vap_time": 51,
                  "favoured": 5},
}
#: Operator re-attempts of one subtask before the next attempt is a hard fault (as the Ch. 6 cell).
MAX_RETRIES = 3


def choose(stats: dict[int, tuple[float, float]], *, tolerance: float = FAILURE_TOLERANCE) -> int | None:
    """The level with the lowest failure rate at the highest speed: among the levels whose failure
    rate is within ``tolerance`` of the lowest, the one with the lowest time (ties: the lower level).

    Parameters
    ----------
    stats : dict of int to (float, float)
        Per level, ``(failure rate, mean time)``.
    tolerance : float, default :data:`FAILURE_TOLERANCE`

    Returns
    -------
    int or None
        None without levels.

    Examples
    --------
    >>> choose({1: (0.10, 32.0), 2: (0.05, 58.0), 3: (0.0, 56.0), 5: (0.0, 56.0), 6: (0.0, 61.0)})
    3
    >>> choose({1: (0.45, 29.0), 3: (0.10, 56.0), 5: (0.05, 52.0), 6: (0.05, 61.0)})
    5
    """
    if not stats:
        return None
    low = min(f for f, _ in stats.values())
    return min((t, a) for a, (f, t) in stats.items() if f <= low + tolerance + 1e-12)[1]


def hand_set_level(autonomous) -> int:
    """The hand-set level that runs the plan with ``autonomous`` subtasks (:data:`LEVELS`; a manual
    P1 makes P3 irrelevant, so every plan of :data:`OPERATOR_SUBTASKS` is one of the six).

    Examples
    --------
    >>> hand_set_level(("P3", "P1", "P4", "P5")), hand_set_level(("P2", "P4", "P5")), hand_set_level(())
    (3, 2, 6)
    """
    manual = _manual(autonomous)
    for a_l, auto in LEVELS.items():
        if _manual(auto) == manual:
            return a_l
    raise AssertionError(manual)  # unreachable: the six levels cover every plan


def _manual(autonomous) -> frozenset[str]:
    """The subtasks of :data:`OPERATOR_SUBTASKS` the operator does under a plan (P3 drops out
    under a manual P1)."""
    manual = set(OPERATOR_SUBTASKS) - set(autonomous)
    if "P1" in manual:
        manual.discard("P3")
    return frozenset(manual)


def vap_ladder(table: dict, fitted) -> dict:
    """Section 2.2's Steps 1-2 and Eq. 2.5-2.7 on a fit of the fixed-mode trials.

    Parameters
    ----------
    table : dict
        The fit's module table (``autonomous_success`` per subtask).
    fitted : Task
        The fitted skeleton.

    Returns
    -------
    dict
        ``ranking`` (:data:`OPERATOR_SUBTASKS` by measured autonomous success, highest first; ties
        in that order), ``rungs`` (level ``k = len(ranking)..0``: ``autonomous``, the hand-set
        ``a_l`` it is, the one-pass ``failure`` and ``time`` predicted) and ``choice`` (the hand-set
        level of the rung :func:`choose` picks).
    """
    import vaplan

    succ = table["autonomous_success"]
    ranking = sorted(OPERATOR_SUBTASKS, key=lambda s: (-(succ.get(s) if succ.get(s) is not None else -1.0),
                                                       OPERATOR_SUBTASKS.index(s)))
    single = one_pass(fitted)
    rungs = []
    for k in range(len(ranking), -1, -1):
        auto = (*ranking[:k], "P4", "P5")
        a_l = hand_set_level(auto)
        pred = vaplan.expected_cost(single, LEVELS[a_l])
        rungs.append({"level": k, "autonomous": sorted(auto), "a_l": a_l,
                      "failure": 1.0 - pred.success_probability, "time": pred.expected_cost})
    pick = choose({r["a_l"]: (r["failure"], r["time"]) for r in rungs})
    return {"ranking": ranking, "rungs": rungs, "choice": pick}


@dataclass
class Chapter2Batch(TrialBatch):
    """A job of the Ch. 2 experiment: trials in the cell on one scenario's layouts, each ending at
    its first fault (``max_failures=0``)."""

    scenario: str = "multi"
    max_retries: int = MAX_RETRIES
    max_failures: int = 0

    def provider(self, task):
        from vaplan.sim.picking.ch2_worlds import ScenarioModules
        from vaplan.sim.picking.pick_operators import make_cell_operators

        ops = {o.name: o for o in make_cell_operators(self.operators, seed=self.seed)}
        return ScenarioModules(self.scenario, seed=self.seed, operators=ops)

    def result(self, provider, trial, run, events):
        out = super().result(provider, trial, run, events)
        out["failed"] = run.result != "success"
        return out


def _cell(rs: list[dict]) -> dict:
    times = [r["cost"] for r in rs]
    return {"time": mean(times), "variance": variance(times), "failure": mean([float(r["failed"]) for r in rs]),
            "n": len(rs)}


def run_chapter2(*, operators: int, trials: int, out: str | os.PathLike, scenarios=SCENARIOS, seed: int = 0,
                 workers: int | None = None,
                 progress: Callable[[str, int, int], None] | None = None) -> ExperimentResult:
    """Run the Ch. 2 experiment (module docstring).

    Parameters
    ----------
    operators : int
        Simulated operators M >= 1.
    trials : int
        N >= 1 trials per operator at each level, and chosen-level trials per operator.
    out : path
        Output directory (created).
    scenarios : iterable of str, default all three
        Of :data:`~vaplan.sim.picking.ch2_worlds.SCENARIOS`.
    seed : int, default 0
    workers : int or None
        Worker processes (>= 1; default ``min(2, CPUs)``).
    progress : callable, optional
        ``progress(label, done, total)`` over the whole experiment's trials.

    Returns
    -------
    ExperimentResult
        ``summary`` has ``scenarios`` (one entry per scenario: ``table_2_1`` and ``table_2_2`` per
        A_L, ``table_2_3``, ``fixed_optimum``, ``vap`` per counting rule, ``chosen``), ``levels``,
        ``published`` and the sizes.
    """
    from vaplan.sim.picking import skeleton

    operators = check_int(operators, "operators", low=1, place="--operators")
    trials = check_int(trials, "trials", low=1, place="--trials")
    workers = check_int(workers, "workers", low=1, allow_none=True, place="--workers")
    scenarios = check_scenarios(scenarios)
    out, rec = open_run(out)
    t_start = time.perf_counter()
    store = rec.forward
    workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))
    ops = [f"op{i + 1}" for i in range(operators)]
    total = len(scenarios) * (len(LEVELS) + 1) * operators * trials
    done = [0]

    def report(label):
        if progress is None:
            return None
        base = done[0]
        return lambda _label, d, _t: progress(label, base + d, total)

    sk = skeleton()
    runner = TrialRunner(rec, batch=Chapter2Batch(seed=seed, operators=operators), workers=workers, chunk=8)

    def run(label, scenario, a_l, ids):
        runner.progress = report(f"{scenario}: {label}")
        rs = runner.run(label, sk, ("plan", LEVELS[a_l]), ids, scenario=scenario, condition=scenario)
        for r in rs:
            r["a_l"] = a_l
        done[0] += len(ids)
        return rs

    per_scenario = {}
    for sc in scenarios:
        fixed = {a_l: run(f"A_L {a_l}", sc, a_l, [(f"ch2-{sc}-L{a_l}-{op}-{k:03d}", op, k)
                                                   for k in range(1, trials + 1) for op in ops])
                 for a_l in LEVELS}
        ev = events_of(store, f"ch2-{sc}-L")
        vap = {}
        for rule in ("local", "thesis"):
            fitted, _pooled, table = fit_modules(sk, ev, attribution=rule, placeholders=True)
            vap[rule] = {**vap_ladder(table, fitted), "autonomous_success": table["autonomous_success"],
                         "manual_success": table["manual_success"]}
        # each operator's own experience, then the chosen-level trials one round at a time
        seen = {op: [r for a_l in LEVELS for r in fixed[a_l] if r["operator"] == op] for op in ops}
        chosen: list[dict] = []
        for k in range(1, trials + 1):
            picks = {}
            for op in ops:
                mine: dict[int, list] = {}
                for r in seen[op]:
                    mine.setdefault(r["a_l"], []).append(r)
                picks[op] = choose({a: (mean([float(x["failed"]) for x in rs]), mean([x["cost"] for x in rs]))
                                    for a, rs in mine.items()})
            for a_l in sorted(set(picks.values())):
                rs = run(f"chosen A_L, round {k}", sc, a_l,
                         [(f"ch2-{sc}-vap-{op}-{k:03d}", op, trials + k) for op in ops if picks[op] == a_l])
                for r in rs:
                    seen[r["operator"]].append(r)
                chosen += rs
        t21 = {a_l: _cell(rs) for a_l, rs in fixed.items()}
        counts = Counter(r["a_l"] for r in chosen)
        top = max(counts.values())
        per_scenario[sc] = {
            "table_2_1": {str(a): {k: v for k, v in c.items() if k != "failure"} for a, c in t21.items()},
            "table_2_2": {str(a): c["failure"] for a, c in t21.items()},
            "table_2_3": {"faults": mean([float(r["failed"]) for r in chosen]),
                          "time_per_item": mean([r["cost"] for r in chosen]),
                          "favoured_a_l": min(a for a, c in counts.items() if c == top), "n": len(chosen),
                          "a_l_counts": {str(a): c for a, c in sorted(counts.items())}},
            "fixed_optimum": choose({a: (c["failure"], c["time"]) for a, c in t21.items()}),
            "vap": vap,
            "faults": dict(Counter(f for rs in fixed.values() for r in rs for f in r["faults"])),
        }
    seconds = time.perf_counter() - t_start
    summary = {"experiment": "chapter2", "operators": operators, "trials": trials, "seed": seed,
               "scenarios": per_scenario,
               "levels": {str(a): {"name": LEVEL_NAMES[a], "autonomous": list(LEVELS[a])} for a in LEVELS},
               "failure_tolerance": FAILURE_TOLERANCE,
               "published": {s: PUBLISHED[s] for s in scenarios},
               "timing": {"wall_seconds": seconds, "sim_seconds": runner.sim_seconds, "workers": workers,
                          "trials": total}}
    write_summary(summary, out)
    from vaplan.sim.picking.ch2_report import plot_chapter2

    plot_chapter2(summary, os.path.join(out, "chapter2.png"))
    rec.close()
    if store is not None and hasattr(store, "close"):
        store.close()
    return ExperimentResult(summary, out, seconds, runner.sim_seconds)
