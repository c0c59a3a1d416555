"""Scale-out: the one place where vaplan cuts long computations into Dask jobs and runs them.

Every long computation (``vaplan sweep``: plans, grids, Monte Carlo, per-operator plans;
``uncertainty --samples`` and ``sensitivity`` with Dask options; :func:`vaplan.sim.simulate`) is a
list of independent jobs ``func(shared, job)``: ``shared`` is the data every job needs (the task),
``job`` the small per-chunk part (a seed and a size, a parameter point, a range of trials).
:func:`imap` runs them and yields ``(index, result)`` as jobs finish; :func:`run_jobs` returns the
results in job order.

Where the jobs run (``scheduler`` / ``local``):

- ``scheduler="tcp://host:8786"``: an existing ``distributed`` cluster (any deployment: ``dask
  scheduler`` + ``dask worker``, SSH, Kubernetes, SLURM via dask-jobqueue). The client connects,
  runs, and disconnects; the cluster keeps running.
- ``local="processes"``: a :class:`distributed.LocalCluster` of ``workers`` single-threaded
  worker processes (default one per core), started once per Python session and reused.
- ``local="threads"``: an in-process cluster of ``workers`` threads; worthwhile where the time
  goes into the compiled kernels (all ``nogil``), not into Python.
- ``local="sync"``: the jobs one after the other in this thread, numba on one thread (the
  sequential reference: one core, as each worker runs them).
- ``local="processes"`` with ``start="share"`` or ``"auto"`` (the CLI's ``--local processes``):
  work-sharing while the workers start, and with ``"auto"`` workers only when they pay off (see
  :func:`imap` and :func:`pays_off`).
- ``local=None``: no Dask at all, the jobs one after the other in this thread with numba's threads
  as they are (what the CLI does without ``--scheduler``, ``--local`` or ``--workers``: a small
  sweep must not pay a cluster's start-up).

The parts:

- the jobs (:mod:`~vaplan.parallel._jobs`): consecutive jobs batched into Dask tasks of about
  :data:`TASK_SECONDS` of measured work, results streamed back (``as_completed``) with at most
  ``window`` tasks in flight, each job's numba kernels on :data:`COMPUTE_THREADS` thread (the
  workers are the parallelism);
- the shared data (:mod:`~vaplan.parallel._shared`): a :class:`Shared` pickled once, addressed by
  its content hash, installed on every worker once (as a worker plugin, so workers that join or
  restart mid-sweep get it too; jobs carry only the key) and built once per process;
- warm workers (:mod:`~vaplan.parallel._warm`): the packages with compiled kernels (planners,
  analysis, sim) :func:`register_warmup` a function that runs them on a tiny task; the
  :class:`WarmUp` plugin runs the client's warm-ups on every worker before its first job, and
  ``dask worker --preload`` runs them while a worker starts (:func:`dask_setup`); worker processes
  keep glibc's dynamic malloc thresholds (:func:`restore_malloc`);
- the clusters' lifecycle (:mod:`~vaplan.parallel._cluster`): :func:`client`, the local clusters,
  :func:`shutdown`, :class:`LoopbackCluster`.

This package imports nothing of vaplan's upper layers (the warm-ups come to it), and
``distributed`` only when a cluster is used.

Results never depend on the number of workers: chunking is fixed by the caller (never by the
worker count), every chunk is seeded from its index, and results are combined in job order.
"""

from __future__ import annotations

from vaplan.parallel._cluster import LEAN, LOCAL, LoopbackCluster, client, shutdown
from vaplan.parallel._jobs import START, TASK_SECONDS, WORKER_START_CPU, imap, pays_off, run_jobs
from vaplan.parallel._shared import RECEIVED, Shared, cpu_seconds, received, task_shared
from vaplan.parallel._warm import (
    COMPUTE_THREADS,
    dask_setup,
    register_warmup,
    registered,
    restore_malloc,
    warm_up,
    warmed,
)

__all__ = ["LOCAL", "Shared", "task_shared", "imap", "run_jobs", "client", "WarmUp", "warm_up", "shutdown",
           "received", "cpu_seconds", "LoopbackCluster", "dask_setup", "restore_malloc", "COMPUTE_THREADS",
           "TASK_SECONDS", "RECEIVED", "register_warmup", "registered", "warmed", "LEAN", "START", "pays_off",
           "WORKER_START_CPU"]


def __getattr__(name: str):
    if name == "WarmUp":  # a distributed.WorkerPlugin: distributed is imported only here
        from vaplan.parallel._plugins import WarmUp

        return WarmUp
    raise AttributeError(f"module 'vaplan.parallel' has no attribute {name!r}")
