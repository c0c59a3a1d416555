"""Monte Carlo trials through the real executive, in parallel Dask worker processes.

:func:`simulate` runs ``trials`` trials of one policy with :class:`SimulatedModules`; each trial is an
:meth:`Executive.run_trial` (same loop, same recording, same fault handling as on a robot). Work is
cut into fixed chunks of trials, each with its own seed derived from ``seed`` and the chunk's first
trial, so the results do not depend on the number of workers. Chunks run as Dask jobs
(:mod:`vaplan.parallel`: local worker processes, or an existing cluster with ``scheduler=``), the
task shipped once per worker; finished chunks stream back and are written to the recorder in one
transaction each (the trial rows and events travel only when there is a recorder).

On a task with loops a trial runs until it finishes (a goal or a terminal failure), following every
failure transition, so the measured cost is the time to finish, restarts included. A trial that
reaches one of the executive's per-trial caps ends ``aborted``; its time to finish is unknown, so
the measured mean is not reported (JSON ``null``) when any trial was aborted, and a plan whose
predicted E(start) is infinite (it may never finish) is reported as such, never as a number.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from vaplan._checks import check_int, clamp_probability
from vaplan.engine import expected_cost
from vaplan.errors import PlanError
from vaplan.model import Task, parse_task
from vaplan.parallel import imap, register_warmup, task_shared
from vaplan.runtime.executive import Executive, FailureHandling
from vaplan.runtime.journal import MemoryRecorder
from vaplan.runtime.outcomes import ABORTED, SUCCESS
from vaplan.runtime.policies import FixedPlan, Policy, VapPlus, VapThreshold
from vaplan.sim.sampled import SimulatedModules, make_operators

__all__ = ["PolicySpec", "SimulationResult", "simulate", "make_policy", "CHUNK"]

#: Trials per work unit (and per store transaction).
CHUNK = 500


@dataclass(frozen=True)
class PolicySpec:
    """A picklable description of a policy: ``kind`` ``level`` (value: int), ``optimal``,
    ``vap`` (value: A_L) or ``plan`` (value: tuple of autonomous subtasks).

    Attributes
    ----------
    kind : {"level", "optimal", "vap", "plan"}
        The policy's kind.
    value : object
        Its argument (None for ``optimal``).
    """

    kind: str
    value: Any = None

    def build(self) -> Policy:
        if self.kind == "level":
            return VapPlus(self.value)
        if self.kind == "optimal":
            return VapPlus("optimal")
        if self.kind == "vap":
            return VapThreshold(self.value)
        if self.kind == "plan":
            return FixedPlan(tuple(self.value))
        raise PlanError(f"unknown policy kind {self.kind!r}; choose from level, optimal, vap, plan")


def make_policy(spec: PolicySpec | Policy) -> Policy:
    """The policy a spec describes (a :class:`Policy` passes through unchanged).

    Parameters
    ----------
    spec : PolicySpec or Policy
        What to build.

    Returns
    -------
    Policy
    """
    return spec if isinstance(spec, Policy) else spec.build()


@dataclass(frozen=True)
class SimulationResult:
    """Summary of a simulated run (the trial rows and events are in the recorder).

    Attributes
    ----------
    task : str
        The task's name.
    policy : str
        The policy simulated.
    level : int or None
        Its autonomy level, when it has one.
    plan : tuple of str
        The autonomous subtasks.
    trials : int
        Trials run.
    successes : int
        Trials that reached a goal.
    faults : int
        Trials that ended in a terminal failure.
    n_events : int
        Events recorded.
    mean_cost : float
        The mean measured trial cost.
    stderr : float
        Its standard error.
    predicted : float
        The engine's E(start) for the plan (Eq. 3.8; ``inf``: it may never finish).
    seconds : float
        Wall time of the run.
    run_id : str
        The run's id in the recorder.
    costs : tuple of float
        Every trial's cost.
    success_probability : float
        The predicted probability of reaching a goal.
    aborted : int
        Trials stopped by a per-trial cap.
    seed : int or None
        The run's seed (None when not recorded).
    """

    task: str
    policy: str
    level: int | None
    plan: tuple[str, ...]
    trials: int
    successes: int
    faults: int
    n_events: int
    mean_cost: float
    stderr: float
    predicted: float  # E(start) of the plan (Eq. 3.13-3.15); inf: the plan may never finish
    seconds: float
    run_id: str
    costs: tuple[float, ...] = field(repr=False, default=())
    success_probability: float = 1.0  # predicted P(reach a goal) of the plan
    aborted: int = 0  # trials ended by a per-trial cap of FailureHandling
    seed: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    @property
    def finishes(self) -> bool:
        """Whether the plan ends with probability 1 (finite predicted E(start))."""
        return math.isfinite(self.predicted)

    @property
    def measured(self) -> float | None:
        """The measured mean time to finish; ``None`` when a trial hit a cap (its time to finish is
        unknown) or the plan never finishes."""
        return self.mean_cost if self.aborted == 0 and self.finishes else None

    @property
    def measured_success(self) -> float:
        """The share of trials that reached a goal."""
        return self.successes / self.trials if self.trials else 0.0

    @property
    def z(self) -> float | None:
        """(measured - predicted) / stderr (``None`` without a measured mean)."""
        if self.measured is None:
            return None
        return (self.mean_cost - self.predicted) / self.stderr if self.stderr > 0 else 0.0

    @property
    def z_p_value(self) -> float | None:
        """The two-sided p-value of :attr:`z` under the model (``P(|Z| >= |z|)``, Z standard normal):
        how often sampling alone gives a mean this far from the prediction."""
        z = self.z
        return None if z is None else math.erfc(abs(z) / math.sqrt(2.0))

    def to_dict(self) -> dict[str, Any]:
        """The JSON of ``vaplan simulate --json`` (``predicted``, ``measured``, ``stderr``, ``z``:
        ``null`` when the plan never finishes or a trial was aborted by a cap)."""
        measured = self.measured
        return {"task": self.task, "policy": self.policy, "level": self.level, "plan": list(self.plan),
                "trials": self.trials, "successes": self.successes, "faults": self.faults,
                "aborted": self.aborted, "n_events": self.n_events, "measured": measured,
                "stderr": self.stderr if measured is not None else None,
                "predicted": self.predicted if self.finishes else None,
                "success_probability": self.success_probability, "measured_success": self.measured_success,
                "z": self.z, "z_p_value": self.z_p_value, "seed": self.seed, "seconds": self.seconds,
                "run_id": self.run_id,
                "executions_per_second": self.n_events / self.seconds if self.seconds > 0 else None}


def _run_chunk(job: dict) -> dict:
    task = job["task"] if "task" in job else parse_task(job["doc"], source=job["source"], warn=False)
    ops = {o.name: o for o in job["operators"]}
    mods = SimulatedModules(task, seed=f"{job['seed']}-{job['k0']}", duration=job["duration"], cv=job["cv"],
                            operators=ops, retry_p=job["retry_p"])
    rec = MemoryRecorder()
    ex = Executive(task, make_policy(job["spec"]), modules=mods, recorder=rec, failure=job["failure"])
    names = [o.name for o in job["operators"]]
    m = len(names)
    costs = []
    succ = aborted = 0
    for k in range(job["k0"], job["k1"]):
        if m:
            op, idx = names[k % m], k // m + 1
        else:
            op, idx = None, k + 1
        r = ex.run_trial(trial_id=f"sim-{job['run_id']}-{k:07d}", operator_id=op, condition=job["condition"],
                         trial_index=idx)
        costs.append(r.cost)
        succ += r.result == SUCCESS
        aborted += r.result == ABORTED
    ex.close()
    return {"k0": job["k0"], "trials": list(rec.trials.values()), "events": rec.events, "logs": rec.logs,
            "costs": costs, "successes": succ, "aborted": aborted}


def _sim_job(task: Task, job: tuple[dict, int, int]) -> dict:
    """One chunk on a Dask worker (``task`` from the worker's cache); the trial rows and events
    only travel back when the caller records them."""
    base, k0, k1 = job
    res = _run_chunk(dict(base, task=task, k0=k0, k1=k1))
    res["n_events"] = len(res["events"])
    if not base["record"]:
        res["trials"], res["events"], res["logs"] = [], [], []
    return res


def simulate(task: Task, policy: PolicySpec | Policy, *, trials: int, operators: int = 0, seed: int = 0,
             workers: int | None = None, recorder: Any = None, failure: FailureHandling | None = None,
             duration: str = "gamma", cv: float = 0.3, retry_p: float = 0.0, condition: str | None = None,
             progress: Callable[[int], None] | None = None, chunk: int = CHUNK,
             scheduler: str | None = None) -> SimulationResult:
    """Run ``trials`` simulated trials of ``task`` under ``policy`` through the executive.

    Parameters
    ----------
    task : Task
        The task to run.
    policy : PolicySpec or Policy
        A :class:`PolicySpec` for parallel runs; a policy object runs in this process only.
    trials : int
        Trials to run.
    seed : int, default 0
        Seed of the run; each chunk of trials gets its own seed derived from it.
    operators : int
        Number of simulated operators (:func:`~vaplan.sim.make_operators`), trials assigned
        round-robin; ``0``: ideal operators (the file's numbers exactly), no operator id.
    workers : int, optional
        Local Dask worker processes (default: the CPU count, 1 for small runs); 1 runs in this
        process. The local cluster is started once per Python session and reused.
    scheduler : str, optional
        Address of an existing Dask cluster (``tcp://host:8786``) to run the chunks on.
    recorder : SQLiteRecorder or MemoryRecorder, optional
        Receives every trial and event (``write_batch`` when available).
    failure : FailureHandling, optional
        What the executive does on faults and its per-trial caps (default ``FailureHandling()``).
    duration : {"gamma", "exponential", "lognormal", "fixed"}, default "gamma"
        The distribution of module durations around their ``cost`` (:func:`duration_sampler`).
    cv : float, default 0.3
        Its coefficient of variation.
    retry_p : float, default 0.0
        Probability that a manual execution is a soft error (a retry) before its outcome is drawn.
    condition : str, optional
        The ``condition`` recorded with every trial.
    progress : callable, optional
        Called with the number of trials finished by each chunk.
    chunk : int, default 500
        Trials per chunk (one Dask task each).

    Returns
    -------
    SimulationResult
        The measured mean trial cost (the time to finish), its standard error, the predicted
        E(start) and success probability, and the trials that ended by an attempt cap.

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.sim import simulate, PolicySpec
    >>> t = vaplan.loads_task('''
    ... name: toy
    ... start: a
    ... subtasks: {P1: pick}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {cost: 2, next: [{to: g, p: 0.9}], failure_cost: 10},
    ...       manual: {cost: 5, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> r = simulate(t, PolicySpec("level", 1), trials=200, seed=1)
    >>> r.predicted, abs(r.z) < 4.5
    (3.0, True)
    """
    trials = check_int(trials, "trials", low=1, error=PlanError)
    operators = check_int(operators, "operators", low=0, error=PlanError)
    chunk = check_int(chunk, "chunk", low=1, error=PlanError)
    workers = check_int(workers, "workers", low=1, allow_none=True, error=PlanError)
    probe = _bound_policy(task, policy)
    pred = expected_cost(task, probe.plan)
    run_id = uuid.uuid4().hex[:10]
    base = {"spec": policy, "seed": seed, "duration": duration, "cv": cv, "retry_p": retry_p,
            "failure": failure or FailureHandling(), "operators": make_operators(operators, seed=seed),
            "run_id": run_id, "condition": condition, "record": recorder is not None}
    ranges = _chunk_ranges(trials, chunk)
    if workers is None:
        workers = 1 if len(ranges) < 2 else min(os.cpu_count() or 1, len(ranges))
    parallel = (workers > 1 or scheduler is not None) and isinstance(policy, PolicySpec)
    collect = _Collector(task, recorder, progress)
    t0 = time.perf_counter()
    if parallel:
        for _, res in imap(_sim_job, [(base, k0, k1) for k0, k1 in ranges], shared=task_shared(task),
                           scheduler=scheduler, local="processes", workers=workers):
            collect.take(res)
    else:
        for k0, k1 in ranges:
            collect.take(_run_chunk(dict(base, task=task, k0=k0, k1=k1)))
    seconds = time.perf_counter() - t0
    return collect.result(task, probe, pred, seconds=seconds, run_id=run_id, seed=seed)


def _bound_policy(task: Task, policy: PolicySpec | Policy) -> Policy:
    """The policy the run's trials follow, bound to ``task`` (so its plan and level are known)."""
    probe = make_policy(policy if isinstance(policy, PolicySpec) else policy)
    if isinstance(policy, PolicySpec) or probe.task is None:
        probe.bind(task)
    return probe


def _chunk_ranges(trials: int, chunk: int) -> list[tuple[int, int]]:
    """The trials' ``[k0, k1)`` ranges, ``chunk`` trials each (the last one shorter)."""
    return [(c * chunk, min(trials, (c + 1) * chunk)) for c in range(math.ceil(trials / chunk))]


class _Collector:
    """Takes the finished chunks (in any order): keeps their costs and counts by first trial,
    writes their rows to ``recorder`` (one ``write_batch`` each when it has one) and reports
    progress."""

    def __init__(self, task: Task, recorder: Any, progress: Callable[[int], None] | None) -> None:
        self.task, self.recorder, self.progress = task, recorder, progress
        self.results: dict[int, dict] = {}

    def take(self, res: dict) -> None:
        n = res["n_events"] if "n_events" in res else len(res["events"])
        self.results[res["k0"]] = {"costs": res["costs"], "successes": res["successes"], "aborted": res["aborted"],
                                   "n": n}
        recorder = self.recorder
        if recorder is not None:
            if hasattr(recorder, "write_batch"):
                recorder.write_batch(res["trials"], res["events"], res["logs"], task=self.task)
            else:
                for t in res["trials"]:
                    recorder.trials[t["trial_id"]] = t
                recorder.events.extend(res["events"])
                recorder.logs.extend(res["logs"])
        if self.progress is not None:
            self.progress(len(res["costs"]))

    def result(self, task: Task, probe: Policy, pred: Any, *, seconds: float, run_id: str,
               seed: int) -> SimulationResult:
        """The run's summary: the costs in trial order, their mean and standard error."""
        results = self.results
        costs = [c for k in sorted(results) for c in results[k]["costs"]]
        n = len(costs)
        mean = math.fsum(costs) / n
        var = math.fsum((c - mean) ** 2 for c in costs) / (n - 1) if n > 1 else 0.0
        succ = sum(r["successes"] for r in results.values())
        aborted = sum(r["aborted"] for r in results.values())
        return SimulationResult(task=task.name, policy=probe.name, level=probe.level, plan=probe.plan, trials=n,
                                successes=succ, faults=n - succ - aborted,
                                n_events=sum(r["n"] for r in results.values()), mean_cost=mean,
                                stderr=math.sqrt(var / n), predicted=float(pred.expected_cost), seconds=seconds,
                                run_id=run_id, costs=tuple(costs),
                                success_probability=float(getattr(pred, "success_probability", 1.0)),
                                aborted=aborted, seed=seed)


def summarize_store(rows: list[Mapping[str, Any]]) -> dict[tuple, tuple[int, float, float]]:
    """Per (level, plan) of finished trial rows: (n, mean cost, standard error).

    Parameters
    ----------
    rows : list of Mapping
        Trial rows of the store (``level``, ``plan``, ``status``, ``cost``).

    Returns
    -------
    dict of tuple to tuple of (int, float, float)
        ``(level, plan) -> (n, mean cost, standard error)``.
    """
    groups: dict[tuple, list[float]] = {}
    for r in rows:
        if r.get("status") == "finished" and r.get("cost") is not None:
            groups.setdefault((r.get("level"), r.get("plan")), []).append(float(r["cost"]))
    out = {}
    for k, cs in groups.items():
        n = len(cs)
        mean = math.fsum(cs) / n
        var = math.fsum((c - mean) ** 2 for c in cs) / (n - 1) if n > 1 else 0.0
        out[k] = (n, mean, math.sqrt(var / n))
    return out


@register_warmup
def _warm_up() -> None:
    """Two simulated trials of a toy task (imports the executive and loads its kernels)."""
    from vaplan.testing import toy_task

    simulate(toy_task(), PolicySpec("optimal"), trials=2, workers=1)
