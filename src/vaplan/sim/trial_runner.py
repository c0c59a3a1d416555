"""An experiment's trials in a simulated cell, run through the real executive on :mod:`vaplan.parallel`.

A phase of an experiment (the data trials of one plan, one level's validation, ...) is a list of
trials ``[(trial_id, operator, trial_index)]`` under one policy. :class:`TrialRunner` cuts it into
jobs (:func:`trial_chunks`), each a :class:`TrialBatch`: the cell's own subclass says how to build
its module provider and what to keep of each trial; :func:`run_batch` runs one job -- a provider,
an executive, the trials one after the other, the recorded rows returned -- in this process or on
a Dask worker (``local="processes"``, the task shipped once per worker). The runner writes every
job's rows to the experiment's recorder in job order, so the store and the results do not depend on
the number of workers, and counts the simulated and the worker seconds.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from vaplan.errors import InputError

__all__ = ["TrialBatch", "TrialRunner", "run_batch", "open_run", "trial_chunks", "events_of"]

Trial = tuple[str, str, int]


@dataclass
class TrialBatch:
    """One worker job: trials of one phase and how to run them (a cell subclasses it).

    A subclass adds the cell's options as fields and defines :meth:`provider`; the other methods
    have defaults. :func:`run_batch` works on a copy, so per-job state set by :meth:`policy` (an
    adaptive policy's estimator, an operator's rule) never leaks into another job.

    Attributes
    ----------
    spec : tuple
        The policy: ``("plan", subtasks)``, ``("level", k)``, ``("vap", a_l)`` or
        ``("optimal", None)``.
    trials : tuple
        ``(trial_id, operator, trial_index)`` of the job.
    seed : int
        The experiment's seed.
    operators : int
        The number of simulated operators ``op1..opM``.
    condition : str or None
        Recorded with every trial.
    max_retries : int
        Operator re-attempts per execution before the next is a fault.
    max_failures : int
        Failure transitions per trial before it ends as an abort.
    """

    spec: tuple = ("plan", ())
    trials: tuple = ()
    seed: int = 0
    operators: int = 0
    condition: str | None = None
    max_retries: int = 3
    max_failures: int = 10

    def provider(self, task):
        """The cell's module provider for this job's trials.

        Parameters
        ----------
        task : Task
            The task the trials run.

        Returns
        -------
        CellProvider
        """
        raise NotImplementedError

    def policy(self, task):
        """The executive's policy for :attr:`spec`.

        Parameters
        ----------
        task : Task
            The task the trials run.

        Returns
        -------
        vaplan.runtime.Policy
        """
        from vaplan.runtime import FixedPlan, VapPlus, VapThreshold

        kind, value = self.spec
        if kind == "plan":
            return FixedPlan(tuple(value))
        if kind == "level":
            return VapPlus(int(value))
        if kind == "optimal":
            return VapPlus("optimal")
        if kind == "vap":
            return VapThreshold(int(value))
        raise InputError(f"unknown policy spec {self.spec!r}")

    def operator_interface(self, task):
        """The executive's operator interface (None: the policy's own choices).

        Parameters
        ----------
        task : Task
            The task the trials run.

        Returns
        -------
        vaplan.runtime.OperatorInterface or None
        """
        return None

    def observe(self, event: dict) -> None:
        """Each recorded event, as it is recorded (an adaptive policy's estimator).

        Parameters
        ----------
        event : dict
            The event row.
        """

    def before_trial(self, provider, trial: Trial) -> None:
        """Before each trial (a perturbation that starts half-way).

        Parameters
        ----------
        provider : CellProvider
            The job's provider.
        trial : tuple of (str, str, int)
            ``(trial_id, operator, trial_index)``.
        """

    def result(self, provider, trial: Trial, run, events: list[dict]) -> dict:
        """What the experiment keeps of one trial (the cell adds its own keys).

        Parameters
        ----------
        provider : CellProvider
            The job's provider.
        trial : tuple of (str, str, int)
            ``(trial_id, operator, trial_index)``.
        run : vaplan.runtime.TrialResult
            The executive's result.
        events : list of dict
            The trial's events.

        Returns
        -------
        dict
            ``trial_id``, ``operator``, ``trial_index``, ``result``, ``cost``, ``level``, ``plan``,
            ``restarts`` and ``faults`` (the fault reasons in order).
        """
        tid, op, idx = trial
        return {"trial_id": tid, "operator": op, "trial_index": idx, "result": run.result, "cost": run.cost,
                "level": run.level, "plan": list(run.plan), "restarts": int(getattr(run, "failures", 0) or 0),
                "faults": [e["reason"] for e in events if e["result"] == "fault" and e.get("reason")]}


def run_batch(task, batch: TrialBatch) -> dict:
    """Run one job's trials in this process through the executive.

    Parameters
    ----------
    task : Task
        The task the trials run.
    batch : TrialBatch
        The job.

    Returns
    -------
    dict
        ``trials``, ``events``, ``logs`` (the recorder's rows), ``results`` (:meth:`TrialBatch.result`
        per trial), ``sim_seconds`` and ``frames`` (the provider's), ``wall`` (seconds).
    """
    from vaplan.runtime import Executive, FailureHandling, MemoryRecorder

    job = replace(batch)
    mods = job.provider(task)

    class _Recorder(MemoryRecorder):
        def add_event(self, event):
            super().add_event(event)
            job.observe(event)

    rec = _Recorder()
    t0 = time.perf_counter()
    ex = Executive(task, job.policy(task), modules=mods, recorder=rec, operator=job.operator_interface(task),
                   failure=FailureHandling(max_retries=job.max_retries, max_failures=job.max_failures))
    results = []
    for trial in job.trials:
        tid, op, idx = trial
        job.before_trial(mods, trial)
        n0 = len(rec.events)
        r = ex.run_trial(trial_id=tid, operator_id=op, condition=job.condition, trial_index=idx)
        results.append(job.result(mods, trial, r, rec.events[n0:]))
    wall = time.perf_counter() - t0
    mods.close()
    ex.close()
    return {"trials": list(rec.trials.values()), "events": rec.events, "logs": rec.logs, "results": results,
            "sim_seconds": mods.sim_seconds, "wall": wall, "frames": mods.frames}


class TrialRunner:
    """Runs an experiment's phases and writes their rows to the experiment's recorder.

    Parameters
    ----------
    recorder : Recorder
        Receives every job's rows (``write_batch``).
    batch : TrialBatch
        The cell's job with the experiment's options; each phase replaces its ``spec`` (and what
        :meth:`run` is given) and ``trials``.
    workers : int
        Worker processes (1: in this process).
    progress : callable, optional
        ``progress(label, done, total)`` after each job.
    chunk : int, default 8
        Trials per job at most.

    Attributes
    ----------
    sim_seconds, wall, task_seconds : float
        Simulated physics seconds, worker seconds and trial time (the trials' costs) so far.
    frames : int
        Camera frames rendered so far.
    """

    def __init__(self, recorder, *, batch: TrialBatch, workers: int,
                 progress: Callable[[str, int, int], None] | None = None, chunk: int = 8) -> None:
        self.recorder = recorder
        self.batch = batch
        self.workers = workers
        self.progress = progress
        self.chunk = chunk
        self.sim_seconds = self.wall = self.task_seconds = 0.0
        self.frames = 0

    def run(self, label: str, task, spec: tuple, trials: list[Trial], *, per_operator: bool = False,
            **options: Any) -> list[dict]:
        """Run ``trials`` of ``task`` under the policy ``spec``; the per-trial results in trial order.

        Parameters
        ----------
        label : str
            The phase's name (progress).
        task : Task
            The task the trials run.
        spec : tuple
            The policy (:attr:`TrialBatch.spec`).
        trials : list of (str, str, int)
            ``(trial_id, operator, trial_index)``.
        per_operator : bool, default False
            One job per operator, its trials in order (state carried over an operator's trials).
        **options
            Fields of the cell's batch to change for this phase.

        Returns
        -------
        list of dict
        """
        chunks = trial_chunks(trials, per_operator=per_operator, workers=self.workers, max_size=self.chunk)
        jobs = [replace(self.batch, spec=spec, trials=tuple(c), **options) for c in chunks]
        out: list[dict] = []
        if self.progress:
            self.progress(label, 0, len(trials))
        for res in self._results(task, jobs):
            self.recorder.write_batch(res["trials"], res["events"], res["logs"])
            out.extend(res["results"])
            self.sim_seconds += res["sim_seconds"]
            self.wall += res["wall"]
            self.frames += res["frames"]
            self.task_seconds += sum(r["cost"] for r in res["results"])
            if self.progress:
                self.progress(label, len(out), len(trials))
        return out

    def _results(self, task, jobs: list[TrialBatch]):
        """The jobs' results in job order (the worker processes finish them in any order)."""
        if self.workers <= 1 or len(jobs) <= 1:
            for j in jobs:
                yield run_batch(task, j)
            return
        from vaplan.parallel import imap, task_shared

        ready: dict[int, dict] = {}
        nxt = 0
        for i, res in imap(run_batch, jobs, shared=task_shared(task), local="processes", workers=self.workers):
            ready[i] = res
            while nxt in ready:
                yield ready.pop(nxt)
                nxt += 1


def open_run(out) -> tuple[str, Any]:
    """Create the output directory ``out`` (the ``--out`` of an experiment) and open a fresh
    ``out/trials.db`` recorder (an earlier run's database and its WAL files are removed), each
    trial committed as a unit.

    Parameters
    ----------
    out : str or os.PathLike
        The output directory.

    Returns
    -------
    tuple of (str, Recorder)
        ``out`` as a string and the recorder.
    """
    from vaplan.runtime import open_recorder

    out = os.fspath(out)
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the output directory: {exc.strerror or exc}", source=out,
                         place="--out") from None
    db = os.path.join(out, "trials.db")
    for suffix in ("", "-wal", "-shm"):
        if os.path.exists(db + suffix):
            os.remove(db + suffix)
    return out, open_recorder(db, durability="trial")


def trial_chunks(trials: list[Trial], *, per_operator: bool, workers: int, max_size: int) -> list[list[Trial]]:
    """``trials`` [(trial_id, operator, trial_index)] as jobs: one per operator, in order
    (``per_operator``: state that carries over an operator's trials), or consecutive runs of at
    most ``max_size`` spread over ``workers``.

    Parameters
    ----------
    trials : list of (str, str, int)
        The phase's trials.
    per_operator : bool
        One job per operator.
    workers : int
        The workers the jobs are spread over.
    max_size : int
        Trials per job at most.

    Returns
    -------
    list of list of (str, str, int)

    Examples
    --------
    >>> trial_chunks([("a", "op1", 1), ("b", "op2", 1), ("c", "op1", 2)], per_operator=True, workers=2, max_size=8)
    [[('a', 'op1', 1), ('c', 'op1', 2)], [('b', 'op2', 1)]]
    """
    if per_operator:
        by_op: dict[str, list] = {}
        for t in trials:
            by_op.setdefault(t[1], []).append(t)
        return list(by_op.values())
    size = max(1, min(max_size, math.ceil(len(trials) / max(1, workers))))
    return [trials[i:i + size] for i in range(0, len(trials), size)]


def events_of(store, prefix: str):
    """The store's events of the trials whose id starts with ``prefix`` (a phase's), in store order.

    Parameters
    ----------
    store : vaplan.data.TrialStore
        The experiment's store.
    prefix : str
        The trial-id prefix.

    Returns
    -------
    pyarrow.Table
    """
    import pyarrow.compute as pc

    ev = store.events()
    return ev.filter(pc.starts_with(ev.column("trial_id"), prefix))
