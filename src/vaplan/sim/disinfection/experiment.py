"""The thesis' Ch. 5 experiment end to end in the simulated disinfection cell.

:func:`run_experiment` for one operator set:

1. **data** (section 5.2: paths chosen so every module is sampled): each of ``M`` simulated
   operators does ``N`` rounds of an all-autonomous trial, an all-manual trial and a mixed trial
   (autonomous alignment with a manual target identification, the only path to a manual P1: the
   skeleton reaches P1 only before an autonomous P2), all through the real executive into the trial
   store ``DIR/trials.db``. Faults follow the task graph's failure transitions (``failure_to``) until
   the trial reaches the goal or a per-trial cap (:data:`MAX_FAILURES`) aborts it;
2. **fit** (:func:`vaplan.data.fit`, local attribution; the failure destinations are learned too),
   then per subtask and mode the nodes labelling the same module are pooled for Table 5.1;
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

import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

from vaplan.errors import InputError

__all__ = ["run_experiment", "ExperimentResult", "RunningFit", "MAX_FAILURES", "MAX_RETRIES", "GLARE",
           "DATA_PLANS"]

#: Operator re-attempts allowed per execution; the next one is a fault of the module.
MAX_RETRIES = 3
#: Failure transitions allowed per trial; past it the trial is aborted (the cap of a looping trial).
MAX_FAILURES = 30
#: Glare on the handle while the perturbed module runs (``--perturb``): the share of the handle's
#: pixels without depth, its colour washed out (:class:`~vaplan.sim.disinfection.world.DoorCell`).
GLARE = 0.6
_ALL = ("P1", "P2", "P3", "P4", "P5", "P6", "P7")
#: Phase 1 plans: all autonomous, all manual, and the mixed plan reaching a manual P1.
DATA_PLANS = {"auto": _ALL, "manual": (), "mixed": ("P2",)}


# ---------------------------------------------------------------------------------------------
# running fit (the adaptive policy's estimator)
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# workers
# ---------------------------------------------------------------------------------------------


def _planner_for(task):
    """:class:`vaplan.analysis.OnlinePlanner` for a task without failure transitions; for one with
    loops the recomputing planner (the incremental planner's kernels assume an acyclic graph)."""
    from vaplan.runtime.policies import RecomputePlanner, default_planner

    loops = any(g.failure_to for n in task.nodes.values() for md in n.modes.values() for g in md.groups)
    return RecomputePlanner(task) if loops else default_planner(task)


def _policy(spec, task):
    from vaplan.runtime import Adaptive, FixedPlan, VapPlus

    kind, value = spec
    if kind == "plan":
        return FixedPlan(tuple(value)), None
    if kind == "level":
        return VapPlus(int(value)), None
    if kind == "adaptive":
        fit = RunningFit(task)
        return Adaptive(target="optimal", planner=_planner_for, estimator=lambda ex, node: fit.estimate()), fit
    raise InputError(f"unknown policy spec {spec!r}")


def _run_job(job: dict) -> dict:
    """Run a list of trials in this process; return the recorded rows and per-trial results."""
    from vaplan.model import parse_task
    from vaplan.runtime import Executive, FailureHandling, MemoryRecorder
    from vaplan.sim.disinfection.modules import DoorModules
    from vaplan.sim.disinfection.operators import make_disinfection_operators
    from vaplan.sim.disinfection.world import DOOR_X, generate_door_scene

    task = parse_task(job["task"], source=job["source"], warn=False)
    ops = {o.name: o for o in make_disinfection_operators(job["m"], seed=job["seed"], operator_set=job["set"])}
    mods = DoorModules(seed=job["seed"], operators=ops)

    def scene(trial_id: str):
        # the scene depends on the operator and trial number only: paired across policies
        key = trial_id.split("-", 1)[1] if job.get("paired") else trial_id
        sc = generate_door_scene(seed=mods.layout_seed(key))
        if job.get("scenes") == "easy":  # straight in front of the door, the handle centred
            sc = replace(sc, start=(DOOR_X - 1.6, 0.0, 0.0), handle_y=0.0)
        return sc

    mods.scenes = scene
    policy, running = _policy(job["spec"], task)
    perturb = job.get("perturb")
    glare_from = job.get("glare_from")

    class _Rec(MemoryRecorder):
        def add_event(self, event):
            super().add_event(event)
            if running is not None:
                running.observe(event)

    rec = _Rec()
    provider = _Perturbed(mods, perturb) if perturb else mods
    ex = Executive(task, policy, modules=provider, recorder=rec,
                   failure=FailureHandling(max_retries=MAX_RETRIES, max_failures=job.get("max_failures", MAX_FAILURES)))
    results = []
    t0 = time.perf_counter()
    for tid, op, idx in job["trials"]:
        if perturb:
            provider.glare = GLARE if idx >= glare_from else 0.0
        n0 = len(rec.events)
        r = ex.run_trial(trial_id=tid, operator_id=op, trial_index=idx)
        evs = rec.events[n0:]
        st = mods.state
        cov = st.coverage[-1] if st is not None and st.trial_id == tid and st.coverage else None
        results.append({"trial_id": tid, "operator": op, "trial_index": idx, "result": r.result, "cost": r.cost,
                        "level": r.level, "plan": list(r.plan), "coverage": cov,
                        "faults": [e["reason"] for e in evs if e["result"] == "fault" and e.get("reason")],
                        "glare": bool(perturb) and idx >= glare_from})
    wall = time.perf_counter() - t0
    mods.close()
    ex.close()
    return {"trials": list(rec.trials.values()), "events": rec.events, "logs": rec.logs, "results": results,
            "sim_seconds": mods.sim_seconds, "wall": wall, "frames": mods.frames}


class _Perturbed:
    """The cell's modules with glare on the handle while ``node`` runs autonomously."""

    #: The wrapped provider's recovery modules run too (without it the executive skips recovery:
    #: a reset would leave the robot where the fault happened).
    provides_recovery = True

    def __init__(self, mods, node: str) -> None:
        self.mods, self.node, self.glare = mods, node, 0.0

    def module_for(self, node: str, mode: str):
        inner = self.mods.module_for(node, mode)
        if node != self.node or mode != "autonomous":
            return inner

        def run(ctx):
            cell = self.mods.cell(ctx)
            before = cell.glare
            cell.glare = max(before, self.glare)
            try:
                return inner(ctx)
            finally:
                cell.glare = before

        return run


class _Runner:
    def __init__(self, recorder, *, m: int, seed: int, operator_set: str, workers: int,
                 progress: Callable[[str, int, int], None] | None, scenes: str = "random",
                 max_failures: int = MAX_FAILURES) -> None:
        self.recorder, self.m, self.seed, self.set, self.scenes = recorder, m, seed, operator_set, scenes
        self.max_failures = max_failures
        self.workers, self.progress = workers, progress
        self.sim_seconds = self.wall = self.task_seconds = 0.0
        self.frames = 0
        self.pool: ProcessPoolExecutor | None = None

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None

    def run(self, label: str, task, spec, trials: list[tuple[str, str, int]], **extra) -> list[dict]:
        """Run ``trials`` [(trial_id, operator, trial_index)] under the policy ``spec``."""
        from vaplan.model import task_to_dict

        base = {"task": task_to_dict(task), "source": task.source or task.name, "m": self.m, "seed": self.seed,
                "set": self.set, "scenes": self.scenes, "max_failures": self.max_failures, "spec": spec, **extra}
        from vaplan.sim._experiment import trial_chunks

        # adaptive: one running fit per operator, trials in order
        chunks = trial_chunks(trials, per_operator=spec[0] == "adaptive", workers=self.workers, max_size=4)
        jobs = [dict(base, trials=c) for c in chunks]
        out: list[dict] = []
        if self.progress:
            self.progress(label, 0, len(trials))
        for res in self._map(jobs):
            self.recorder.write_batch(res["trials"], res["events"], res["logs"])
            out.extend(res["results"])
            self.sim_seconds += res["sim_seconds"]
            self.wall += res["wall"]
            self.frames += res["frames"]
            self.task_seconds += sum(r["cost"] for r in res["results"])
            if self.progress:
                self.progress(label, len(out), len(trials))
        return out

    def _map(self, jobs):
        if self.workers > 1 and len(jobs) > 1:
            if self.pool is None:
                import multiprocessing as mp

                ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
                self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
            yield from self.pool.map(_run_job, jobs)
        else:
            for j in jobs:
                yield _run_job(j)


# ---------------------------------------------------------------------------------------------
# the experiment
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`run_experiment` measured (``summary`` is ``DIR/summary.json``)."""

    summary: dict
    out: str
    seconds: float


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return math.fsum(xs) / len(xs) if xs else None


def _positive(name: str, v) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise InputError(f"must be a positive integer, got {v!r}", place=name)


def run_experiment(*, operators: int, trials: int, out: str | os.PathLike, operator_set: str = "average",
                   seed: int = 0, workers: int | None = None, perturb: str | None = None,
                   low_performer: bool = True, scenes: str = "random", max_failures: int = MAX_FAILURES,
                   progress: Callable[[str, int, int], None] | None = None) -> ExperimentResult:
    """Run the Ch. 5 experiment (see the module docstring).

    Parameters
    ----------
    operators : int
        Simulated operators M >= 1 (:func:`vaplan.sim.disinfection.operators.make_disinfection_operators`).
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
    from vaplan.sim.disinfection.operators import OPERATOR_SETS

    _positive("--operators", operators)
    _positive("--trials", trials)
    if workers is not None:
        _positive("--workers", workers)
    if operator_set not in OPERATOR_SETS:
        raise InputError(f"unknown operator set {operator_set!r}; expected average or low", place="--operator-set")
    if isinstance(max_failures, bool) or not isinstance(max_failures, int) or max_failures < 0:
        raise InputError(f"must be a non-negative integer, got {max_failures!r}", place="max_failures")
    if scenes not in ("random", "easy"):
        raise InputError(f"unknown scenes {scenes!r}; expected random or easy", place="scenes")
    sk = skeleton()
    if perturb is not None:
        node = sk.nodes.get(perturb)
        if node is None or "autonomous" not in node.modes or node.kind != "assignable":
            choices = ", ".join(n for n, v in sk.nodes.items() if v.kind == "assignable" and "autonomous" in v.modes)
            raise InputError(f"unknown node {perturb!r} with an autonomous module; expected one of {choices}",
                             place="--perturb")
    from vaplan.sim._experiment import open_run

    out, rec = open_run(out)
    t_start = time.perf_counter()
    store = rec.forward
    workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))
    runners = []
    try:
        main = _Runner(rec, m=operators, seed=seed, operator_set=operator_set, workers=workers, progress=progress,
                       scenes=scenes, max_failures=max_failures)
        runners.append(main)
        summary, fitted, ladder, ids = _phases(main, store, sk, "", operators=operators, trials=trials, out=out)
        summary.update(operator_set=operator_set, seed=seed)
        _dump(summary, out)  # a long run's main result survives an interruption of the rest
        if perturb:
            summary["perturbation"] = _perturbation(main, fitted, ladder, perturb, ids, trials)
            _dump(summary, out)
        if low_performer and operator_set != "low":
            m_low = max(2, operators // 2)
            low = _Runner(rec, m=m_low, seed=seed, operator_set="low", workers=workers, progress=progress,
                          scenes=scenes, max_failures=max_failures)
            runners.append(low)
            n_low = max(1, trials // 2)
            summary["low_performer"] = _phases(low, store, sk, "low-", operators=m_low, trials=n_low, out=None)[0]
        elif operator_set == "low":
            summary["low_performer"] = {k: summary[k] for k in _CORE}
        else:
            summary["low_performer"] = None
    finally:
        for r in runners:
            r.close()
    seconds = time.perf_counter() - t_start
    wall = sum(r.wall for r in runners)
    task_s = sum(r.task_seconds for r in runners)
    sim_s = sum(r.sim_seconds for r in runners)
    summary["timing"] = {"wall_seconds": seconds, "worker_seconds": wall, "task_seconds": task_s,
                         "physics_seconds": sim_s, "sim_seconds": task_s,
                         "real_time_factor": task_s / wall if wall > 0 else None,
                         "physics_real_time_factor": sim_s / wall if wall > 0 else None,
                         "frames": sum(r.frames for r in runners), "workers": workers}
    _dump(summary, out)
    from vaplan.sim.disinfection.report import write_report

    write_report(summary, os.path.join(out, "report.html"))
    rec.close()
    if store is not None and hasattr(store, "close"):
        store.close()
    return ExperimentResult(summary, out, seconds)


def _dump(summary: dict, out: str) -> None:
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2, default=float)


_CORE = ("optimal_level", "levels", "average_error", "autonomous_success", "manual_success", "autonomous_time",
         "manual_time", "module_n", "optimum", "faults", "coverage", "table_5_5", "table_5_6", "operators")


def _phases(runner, store, sk, prefix: str, *, operators: int, trials: int, out: str | None):
    """Data, fit, ladder, every level, compare, diagnostics; returns (summary, fitted, ladder, ids)."""
    import pyarrow.compute as pc

    import vaplan
    from vaplan.analysis.diagnostics import diagnostics
    from vaplan.data import compare, fit
    from vaplan.sim.cell.experiment import pool_by_subtask

    ops = [f"op{i + 1}" for i in range(operators)]
    tag = "low " if prefix else ""

    def ids(name):
        return [(f"{prefix}{name}-{op}-{k:03d}", op, k) for k in range(1, trials + 1) for op in ops]

    def events_of(start: str):
        ev = store.events()
        return ev.filter(pc.starts_with(ev.column("trial_id"), start))

    data = {name: runner.run(f"{tag}data {name}", sk, ("plan", plan), ids(f"data{name}"))
            for name, plan in DATA_PLANS.items()}
    data_events = _without_aborts(events_of(f"{prefix}data"), [r for rs in data.values() for r in rs])
    fr = fit(sk, data_events, warn=False)
    fitted, pooled = pool_by_subtask(fr.task, fr)
    if out is not None:
        vaplan.write_task(fitted, os.path.join(out, "fitted.yaml"),
                          header=f"Fitted from the simulated disinfection cell, M={operators}, N={trials}")
    ladder = vaplan.levels(fitted)
    best = vaplan.optimum(fitted)
    level_results = {lv.level: runner.run(f"{tag}level {lv.level}", fitted, ("level", lv.level),
                                          ids(f"level{lv.level}"))
                     for lv in ladder.levels}
    cmp = compare(fitted, events_of(f"{prefix}level"))
    rows = [{"level": r.level, "predicted": r.predicted, "measured": r.measured, "n": r.n, "stderr": r.stderr,
             "autonomous": list(ladder.levels[r.level].autonomous), "aborted": sum(
                 x["result"] != "success" for x in level_results[r.level])} for r in cmp.levels]
    rate, tm = {}, {}
    for mode in ("autonomous", "manual"):
        rate[mode] = {s: pooled[(s, mode)]["p"] for s in sk.switchable if (s, mode) in pooled}
        tm[mode] = {s: pooled[(s, mode)]["cost"] for s in sk.switchable if (s, mode) in pooled}
    diag = diagnostics(fitted, store=data_events).to_dict()
    every = [r for rs in list(data.values()) + list(level_results.values()) for r in rs]
    summary = {
        "optimal_level": ladder.optimal_level,
        "levels": rows,
        "average_error": cmp.average_error,
        "autonomous_success": rate["autonomous"],
        "manual_success": rate["manual"],
        "autonomous_time": tm["autonomous"],
        "manual_time": tm["manual"],
        "module_n": {f"{s}/{m}": pooled.get((s, m), {"n": 0})["n"] for s in sk.switchable
                     for m in ("autonomous", "manual")},
        "optimum": {"autonomous": list(best.autonomous), "expected_cost": best.expected_cost},
        "ladder": [{"level": lv.level, "switched": lv.switched, "autonomous": list(lv.autonomous),
                    "expected_cost": lv.expected_cost} for lv in ladder.levels],
        "faults": dict(Counter(_reason_kind(f) for r in every for f in r["faults"])),
        "coverage": {"mean": _mean([r["coverage"] for r in every]),
                     "per_level": {str(lv): _mean([r["coverage"] for r in rs]) for lv, rs in level_results.items()}},
        "table_5_5": {**diag["eq_3_36"], "f_H": diag["f_H"], "order": diag["order"]},
        "table_5_6": diag["robustness"],
        "diagnostics_disagreements": diag["disagreements"],
        "data_trials": {name: _outcomes(rs) for name, rs in data.items()},
        "operators": operators,
        "trials": trials,
    }
    return summary, fitted, ladder, ids


def _perturbation(runner, fitted, ladder, node: str, ids, trials: int) -> dict:
    """The optimal level's fixed plan against the adaptive policy, glare on ``node`` from half-way."""
    glare_from = trials // 2 + 1
    plan = ladder.levels[ladder.optimal_level].autonomous
    got = {"fixed": runner.run("perturbed fixed", fitted, ("plan", plan), ids("pfixed"), perturb=node,
                               glare_from=glare_from, paired=True),
           "adaptive": runner.run("perturbed adaptive", fitted, ("adaptive", None), ids("padapt"), perturb=node,
                                  glare_from=glare_from, paired=True)}
    res = {"node": node, "glare": GLARE, "from_trial": glare_from, "fixed_plan": list(plan)}
    for name, rs in got.items():
        before = [r["cost"] for r in rs if not r["glare"]]
        after = [r["cost"] for r in rs if r["glare"]]
        res[name] = {"before": _mean(before), "after": _mean(after), "n_before": len(before),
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


def _outcomes(rs: list[dict]) -> dict:
    return {"n": len(rs), "success": sum(r["result"] == "success" for r in rs),
            "mean_cost": _mean([r["cost"] for r in rs])}


def print_progress(label: str, done: int, total: int, *, stream=None) -> None:
    """A one-line text progress bar on stderr (the picking cell's)."""
    from vaplan.sim.cell.experiment import print_progress as bar

    bar(label, done, total, stream=stream)
