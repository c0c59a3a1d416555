"""The thesis' Ch. 5 experiment end to end in the simulated disinfection cell.

:func:`run_experiment` for one operator set:

1. **data** (section 5.2: "internal branches selected such as to uniformly sample all
   transitions"): each of ``M`` simulated operators does ``N`` rounds of the eight plans of
   :data:`DATA_PLANS`, which together run every module of every node after each mode of the node
   before it (:func:`uncovered_transitions` is empty for them), all through the real executive into
   the trial store ``DIR/trials.db``. Faults follow the task graph's failure transitions
   (``failure_to``) until the trial reaches the goal or a per-trial cap (:data:`MAX_FAILURES`)
   aborts it;
2. **fit** (:func:`vaplan.data.fit`, local attribution; the failure destinations are learned too),
   then per subtask and mode the nodes labelling the same module are pooled for Table 5.1; the same
   data fitted again under the thesis' counting (``attribution="thesis"``: a fault charges every
   module run before it in its trial, a manual re-try is a failure) gives Table 5.1 as the thesis
   counts, and its VAP+ ladder (``summary.json`` ``thesis_counting``; the plans run are the local
   fit's); the learning analysis fits after each data round under both rules (``learning``,
   ``learning_stable_from``: :func:`vaplan.sim.phases.learning`);
3. **plan**: the VAP+ ladder (Alg. 3.1) and the optimum of the fitted task;
4. **validate**: every level's plan run ``N`` times by each operator (Table 5.2);
5. **compare** (:func:`vaplan.data.compare`) predicted vs measured per level; the thesis'
   diagnostics (:func:`vaplan.analysis.diagnostics`: Eq. 3.36 as Table 5.5, Eq. 3.44/3.45 as
   Table 5.6) on the fitted task with the per-operator spread from the data phase;
6. **low performer** (Tables 5.3, 5.4): the same with the low-performing operator set, smaller;
7. optionally **perturbation** (``perturb=NODE``, beyond the thesis: its section 5.2 plan, never
   run): from half-way through the phase, NODE's autonomous module runs with glare on the handle
   (extra invalid depth); the optimal level's fixed plan against the :class:`vaplan.runtime.Adaptive`
   policy re-planning online from a running fit (:class:`RunningFit`) of the trials it sees (the
   ladder recomputed on every change: :class:`vaplan.analysis.OnlinePlanner` is for acyclic task
   graphs, and this one has failure transitions). Both policies see the same scenes (paired by trial number).

Writes ``DIR/summary.json``, ``DIR/report.html``, ``DIR/fitted.yaml`` and ``DIR/trials.db``.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace

from vaplan._checks import check_int
from vaplan.errors import InputError
from vaplan.sim.phases import (
    ExperimentResult,
    fit_and_validate,
    learning,
    learning_stable_from,
    mean,
    print_progress,
    thesis_counting,
    trial_outcomes,
    write_summary,
)
from vaplan.sim.trial_runner import TrialBatch, TrialRunner, events_of, open_run

__all__ = ["run_experiment", "ExperimentResult", "RunningFit", "MAX_FAILURES", "MAX_RETRIES", "GLARE",
           "DATA_PLANS", "DoorBatch", "print_progress", "plan_transitions", "uncovered_transitions"]

#: Operator re-attempts allowed per execution; the next one is a fault of the module.
MAX_RETRIES = 3
#: Failure transitions allowed per trial; past it the trial is aborted (the cap of a looping trial).
MAX_FAILURES = 30
#: Glare on the handle while the perturbed module runs (``--perturb``): the share of the handle's
#: pixels without depth, its colour washed out (:class:`~vaplan.sim.disinfection.door_world.DoorCell`).
GLARE = 0.6
_ALL = ("P1", "P2", "P3", "P4", "P5", "P6", "P7")
#: Phase 1 plans (name: autonomous subtasks). P5-P7 are split by P4's mode (the skeleton's
#: ``*_mb`` nodes follow a manual P4), so P4 autonomous in four plans and manual in four, whose
#: (P5, P6, P7) modes are aaa, amm, mam, mma after an autonomous P4 and mmm, maa, ama, aam after a
#: manual one: each P5/P6/P7 node then runs in both modes after both modes of the node before it;
#: P2-P4 and P1 (reached only before an autonomous P2) are covered on the way.
DATA_PLANS = {"auto": _ALL, "a245": ("P2", "P4", "P5"), "a1346": ("P1", "P3", "P4", "P6"), "a47": ("P4", "P7"),
              "manual": (), "a12367": ("P1", "P2", "P3", "P6", "P7"), "a57": ("P5", "P7"),
              "a2356": ("P2", "P3", "P5", "P6")}


def plan_transitions(task, plan) -> set[tuple[str, str, str, str]]:
    """The transitions ``(node, mode, next node, its mode)`` a trial of ``plan`` (autonomous
    subtasks) can take between two modules along the task graph's outcomes (every outcome of a mode,
    no failure transitions).

    Parameters
    ----------
    task : Task
        The task graph.
    plan : iterable of str
        The autonomous subtasks.

    Returns
    -------
    set of tuple of (str, str, str, str)
    """
    plan = set(plan)

    def mode_of(nid):
        node = task.nodes[nid]
        if node.kind != "assignable":
            return next(iter(node.modes), None)
        want = "autonomous" if node.subtask in plan else "manual"
        return want if want in node.modes else next(iter(node.modes))

    out, seen, todo = set(), set(), [task.start]
    while todo:
        nid = todo.pop()
        if nid in seen or task.nodes[nid].kind == "goal":
            continue
        seen.add(nid)
        mode = mode_of(nid)
        for g in task.nodes[nid].modes[mode].groups:
            for o in g.outcomes:
                nxt = task.nodes[o.to]
                if task.nodes[nid].kind == "assignable" and nxt.kind == "assignable":
                    out.add((nid, mode, o.to, mode_of(o.to)))
                todo.append(o.to)
    return out


def uncovered_transitions(task, plans) -> set[tuple[str, str, str, str]]:
    """The transitions ``(node, mode, next node, next mode)`` of ``task`` that no plan of ``plans``
    takes: for every outcome edge between two assignable nodes, every mode of the first whose
    outcomes include the second, and every mode of the second (empty: every module is sampled after
    both modes of its predecessor).

    Parameters
    ----------
    task : Task
        The task graph.
    plans : iterable of iterable of str
        The data phase's plans.

    Returns
    -------
    set of tuple of (str, str, str, str)
    """
    want = set()
    for nid, node in task.nodes.items():
        if node.kind != "assignable":
            continue
        for mode, md in node.modes.items():
            for g in md.groups:
                for o in g.outcomes:
                    nxt = task.nodes[o.to]
                    if nxt.kind == "assignable":
                        want |= {(nid, mode, o.to, m) for m in nxt.modes}
    got = set().union(*(plan_transitions(task, p) for p in plans))
    return want - got


class RunningFit:
    """Exponentially forgetting estimates of the single-outcome modes' success probability and
    cost, started from a fitted task (prior weight ``prior``) and fed the executive's events.

    ``estimate()`` returns ``{path: value}`` for the modes whose numbers moved (the key paths of
    :meth:`vaplan.model.Task.parameters`), for :class:`vaplan.runtime.Adaptive`'s ``estimator``.
    """

    def __init__(self, task, *, prior: float = 6.0, forget: float = 0.85) -> None:
        self.forget = forget
        self.stats: dict[tuple[str, str], list[float]] = {}  # [weight, successes, cost sum]
        self.sent: dict[str, float] = {}
        for nid, node in task.nodes.items():
            if node.kind != "assignable":
                continue
            for mode, md in node.modes.items():
                if len(md.groups) == 1 and len(md.groups[0].outcomes) == 1 and md.cost > 0:
                    p = md.groups[0].outcomes[0].p
                    self.stats[(nid, mode)] = [prior, prior * p, prior * md.cost]
        self._open: dict[tuple[str, str], float] = {}

    def observe(self, event) -> None:
        key = (event.get("node"), event.get("mode"))
        s = self.stats.get(key)
        if s is None:
            return
        dur = float(event["end"] - event["start"])
        if event["result"] == "retry":  # a retry's time belongs to the attempt that follows it
            self._open[key] = self._open.get(key, 0.0) + dur
            return
        dur += self._open.pop(key, 0.0)
        f = self.forget
        s[0] = f * s[0] + 1.0
        s[1] = f * s[1] + (event["result"] == "success")
        s[2] = f * s[2] + dur

    def estimate(self, *_args) -> dict[str, float]:
        out = {}
        for (nid, mode), (w, ok, cost) in self.stats.items():
            for path, v in ((f"nodes.{nid}.{mode}.next[0].p", min(max(ok / w, 0.02), 1.0)),
                            (f"nodes.{nid}.{mode}.cost", max(cost / w, 0.0))):
                v = round(v, 4)
                if self.sent.get(path) != v:
                    out[path] = self.sent[path] = v
        return out


def _planner_for(task):
    """:class:`vaplan.analysis.OnlinePlanner` for a task without failure transitions; for one with
    loops the recomputing planner (the incremental planner's kernels assume an acyclic graph)."""
    from vaplan.runtime.policies import RecomputePlanner, default_planner

    loops = any(g.failure_to for n in task.nodes.values() for md in n.modes.values() for g in md.groups)
    return RecomputePlanner(task) if loops else default_planner(task)


@dataclass
class DoorBatch(TrialBatch):
    """A job of the disinfection experiment.

    Attributes
    ----------
    operator_set : {"average", "low"}
        The simulated operators (:func:`~vaplan.sim.disinfection.door_operators.make_disinfection_operators`).
    scenes : {"random", "easy"}
        The layouts (``easy``: straight in front of the door, the handle centred).
    paired : bool
        A trial's layout depends on its operator and number only (the same scenes across policies).
    glare_node : str or None
        The node whose autonomous module sees :data:`GLARE` from trial ``glare_from`` on.
    glare_from : int
        The first trial index with the glare.
    """

    operator_set: str = "average"
    scenes: str = "random"
    paired: bool = False
    glare_node: str | None = None
    glare_from: int = 1
    max_retries: int = MAX_RETRIES
    max_failures: int = MAX_FAILURES

    def provider(self, task):
        from vaplan.sim.disinfection.door_modules import DoorModules
        from vaplan.sim.disinfection.door_operators import make_disinfection_operators
        from vaplan.sim.disinfection.door_world import DOOR_X, generate_door_scene

        ops = {o.name: o for o in make_disinfection_operators(self.operators, seed=self.seed,
                                                              operator_set=self.operator_set)}
        mods = DoorModules(seed=self.seed, operators=ops, glare_node=self.glare_node)

        def scene(trial_id: str):
            # the scene depends on the operator and trial number only: paired across policies
            key = trial_id.split("-", 1)[1] if self.paired else trial_id
            sc = generate_door_scene(seed=mods.layout_seed(key))
            if self.scenes == "easy":  # straight in front of a clean door, the handle centred, calibrated
                sc = replace(sc.clean(), start=(DOOR_X - 1.6, 0.0, 0.0), handle_y=0.0)
            return sc

        mods.scenes = scene
        return mods

    def policy(self, task):
        kind, _value = self.spec
        self._fit = None
        if kind != "adaptive":
            return super().policy(task)
        from vaplan.runtime import Adaptive

        fit = self._fit = RunningFit(task)
        return Adaptive(target="optimal", planner=_planner_for, estimator=lambda ex, node: fit.estimate())

    def observe(self, event):
        if self._fit is not None:
            self._fit.observe(event)

    def before_trial(self, provider, trial):
        if self.glare_node is not None:
            provider.node_glare = GLARE if trial[2] >= self.glare_from else 0.0

    def result(self, provider, trial, run, events):
        out = super().result(provider, trial, run, events)
        st = provider.state
        cov = st.coverage[-1] if st is not None and st.trial_id == trial[0] and st.coverage else None
        out.update(coverage=cov, glare=self.glare_node is not None and trial[2] >= self.glare_from)
        return out


def run_experiment(*, operators: int, trials: int, out: str | os.PathLike, operator_set: str = "average",
                   seed: int = 0, workers: int | None = None, perturb: str | None = None,
                   low_performer: bool = True, scenes: str = "random", max_failures: int = MAX_FAILURES,
                   progress: Callable[[str, int, int], None] | None = None) -> ExperimentResult:
    """Run the Ch. 5 experiment (see the module docstring).

    Parameters
    ----------
    operators : int
        Simulated operators M >= 1 (:func:`vaplan.sim.disinfection.door_operators.make_disinfection_operators`).
    trials : int
        N >= 1 trials per operator in each phase (data rounds, each level, each perturbed policy).
    out : path
        Output directory (created).
    operator_set : "average" | "low"
        The operators of the main run; with ``low_performer`` the low set also runs, smaller (half
        as many operators, at least 2 for the spread of Eq. 3.36, and half the trials, at least 1),
        unless it is the main set.
    perturb : str, optional
        A node of the task graph with an autonomous module, made worse half-way (glare).
    scenes : "random" | "easy"
        ``random``: the cell's random layouts (section 5.1.1: a random pose facing the door);
        ``easy``: the robot straight in front of the door, the handle centred (quick runs, tests).
    max_failures : int
        Failure transitions allowed per trial before it is aborted (:data:`MAX_FAILURES`); an
        aborted trial's time counts as measured, so a small cap is for quick runs only.
    """
    from vaplan.sim.disinfection import skeleton
    from vaplan.sim.disinfection.door_operators import OPERATOR_SETS

    operators = check_int(operators, "operators", low=1, place="--operators")
    trials = check_int(trials, "trials", low=1, place="--trials")
    workers = check_int(workers, "workers", low=1, allow_none=True, place="--workers")
    if operator_set not in OPERATOR_SETS:
        raise InputError(f"unknown operator set {operator_set!r}; expected average or low", place="--operator-set")
    max_failures = check_int(max_failures, "max_failures", low=0, place="max_failures")
    if scenes not in ("random", "easy"):
        raise InputError(f"unknown scenes {scenes!r}; expected random or easy", place="scenes")
    sk = skeleton()
    if perturb is not None:
        node = sk.nodes.get(perturb)
        if node is None or "autonomous" not in node.modes or node.kind != "assignable":
            choices = ", ".join(n for n, v in sk.nodes.items() if v.kind == "assignable" and "autonomous" in v.modes)
            raise InputError(f"unknown node {perturb!r} with an autonomous module; expected one of {choices}",
                             place="--perturb")
    out, rec = open_run(out)
    t_start = time.perf_counter()
    store = rec.forward
    workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))

    def runner(m: int, op_set: str) -> TrialRunner:
        batch = DoorBatch(seed=seed, operators=m, operator_set=op_set, scenes=scenes, max_failures=max_failures)
        return TrialRunner(rec, batch=batch, workers=workers, progress=progress, chunk=4)

    main = runner(operators, operator_set)
    runners = [main]
    summary, fitted, ladder, ids = _phases(main, store, sk, "", operators=operators, trials=trials, out=out)
    summary.update(operator_set=operator_set, seed=seed)
    write_summary(summary, out)  # a long run's main result survives an interruption of the rest
    if perturb:
        summary["perturbation"] = _perturbation(main, fitted, ladder, perturb, ids, trials)
        write_summary(summary, out)
    if low_performer and operator_set != "low":
        m_low = max(2, operators // 2)
        low = runner(m_low, "low")
        runners.append(low)
        n_low = max(1, trials // 2)
        summary["low_performer"] = _phases(low, store, sk, "low-", operators=m_low, trials=n_low, out=None)[0]
    elif operator_set == "low":
        summary["low_performer"] = {k: summary[k] for k in _CORE}
    else:
        summary["low_performer"] = None
    seconds = time.perf_counter() - t_start
    wall = sum(r.wall for r in runners)
    task_s = sum(r.task_seconds for r in runners)
    sim_s = sum(r.sim_seconds for r in runners)
    summary["timing"] = {"wall_seconds": seconds, "worker_seconds": wall, "task_seconds": task_s,
                         "physics_seconds": sim_s, "sim_seconds": task_s,
                         "real_time_factor": task_s / wall if wall > 0 else None,
                         "physics_real_time_factor": sim_s / wall if wall > 0 else None,
                         "frames": sum(r.frames for r in runners), "workers": workers}
    write_summary(summary, out)
    from vaplan.sim.disinfection.door_report import write_report

    write_report(summary, os.path.join(out, "report.html"))
    rec.close()
    if store is not None and hasattr(store, "close"):
        store.close()
    return ExperimentResult(summary, out, seconds, sim_s)


_CORE = ("optimal_level", "levels", "average_error", "autonomous_success", "manual_success", "autonomous_time",
         "manual_time", "module_n", "optimum", "faults", "coverage", "table_5_5", "table_5_6", "operators",
         "thesis_counting", "learning", "learning_stable_from")


def _phases(runner, store, sk, prefix: str, *, operators: int, trials: int, out: str | None):
    """Data, fit, ladder, every level, compare, diagnostics; returns (summary, fitted, ladder, ids)."""
    from vaplan.analysis.diagnostics import diagnostics

    ops = [f"op{i + 1}" for i in range(operators)]
    tag = "low " if prefix else ""

    def ids(name):
        return [(f"{prefix}{name}-{op}-{k:03d}", op, k) for k in range(1, trials + 1) for op in ops]

    data = {name: runner.run(f"{tag}data {name}", sk, ("plan", plan), ids(f"data{name}"))
            for name, plan in DATA_PLANS.items()}
    data_events = _without_aborts(events_of(store, f"{prefix}data"), [r for rs in data.values() for r in rs])
    v = fit_and_validate(runner, store, sk, data_events, ids, prefix=prefix, label=tag,
                         fitted_path=None if out is None else os.path.join(out, "fitted.yaml"),
                         header=f"Fitted from the simulated disinfection cell, M={operators}, N={trials}")
    level_results = v.level_results
    rows = [dict(r, aborted=sum(x["result"] != "success" for x in level_results[r["level"]])) for r in v.rows()]
    diag = diagnostics(v.fitted, store=data_events).to_dict()
    every = [r for rs in list(data.values()) + list(level_results.values()) for r in rs]
    summary = v.summary(sk, rows=rows)
    summary.update({
        "faults": dict(Counter(_reason_kind(f) for r in every for f in r["faults"])),
        "coverage": {"mean": mean([r["coverage"] for r in every]),
                     "per_level": {str(lv): mean([r["coverage"] for r in rs]) for lv, rs in level_results.items()}},
        "table_5_5": {**diag["eq_3_36"], "f_H": diag["f_H"], "order": diag["order"]},
        "table_5_6": diag["robustness"],
        "diagnostics_disagreements": diag["disagreements"],
        "data_trials": {name: trial_outcomes(rs) for name, rs in data.items()},
        "thesis_counting": thesis_counting(sk, data_events),
        "learning": learning(sk, data_events, trials),
        "operators": operators,
        "trials": trials,
    })
    summary["learning_stable_from"] = learning_stable_from(summary["learning"])
    return summary, v.fitted, v.ladder, ids


def _perturbation(runner, fitted, ladder, node: str, ids, trials: int) -> dict:
    """The optimal level's fixed plan against the adaptive policy, glare on ``node`` from half-way."""
    glare_from = trials // 2 + 1
    plan = ladder.levels[ladder.optimal_level].autonomous
    got = {"fixed": runner.run("perturbed fixed", fitted, ("plan", plan), ids("pfixed"), glare_node=node,
                               glare_from=glare_from, paired=True),
           "adaptive": runner.run("perturbed adaptive", fitted, ("adaptive", None), ids("padapt"), glare_node=node,
                                  glare_from=glare_from, paired=True, per_operator=True)}  # one running fit per operator
    res = {"node": node, "glare": GLARE, "from_trial": glare_from, "fixed_plan": list(plan)}
    for name, rs in got.items():
        before = [r["cost"] for r in rs if not r["glare"]]
        after = [r["cost"] for r in rs if r["glare"]]
        res[name] = {"before": mean(before), "after": mean(after), "n_before": len(before),
                     "n_after": len(after), "aborted": sum(r["result"] != "success" for r in rs),
                     "plans_after": dict(Counter(",".join(r["plan"]) for r in rs if r["glare"]))}
    return res


def _without_aborts(events, results: list[dict]):
    """The events without the last fault (and what follows it) of each aborted trial, in store
    order: a trial stopped at the experiment's
    cap of failure transitions ends in a fault with no destination, which the fit would read as a
    terminal failure of that module (the cell itself would have followed its failure transition)."""
    import pyarrow as pa

    aborted = {r["trial_id"] for r in results if r["result"] == "aborted"}
    if not aborted:
        return events
    ids = events.column("trial_id").to_pylist()
    res = events.column("result").to_pylist()
    cut = {t: i for i, t in enumerate(ids) if t in aborted and res[i] == "fault"}  # the last fault
    keep = [t not in cut or i < cut[t] for i, t in enumerate(ids)]  # it and its recovery row go
    return events.filter(pa.array(keep))


def _reason_kind(reason: str) -> str:
    """A fault reason without its numbers (``coverage 71% below 90%`` -> ``coverage below threshold``)."""
    r = reason.split(";")[0].split(":")[0]
    if r.startswith("coverage"):
        return "coverage below threshold"
    if r.startswith("misaligned"):
        return "misaligned"
    return r
