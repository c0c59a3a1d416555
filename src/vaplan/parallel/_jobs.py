"""The job helpers: :func:`imap` and :func:`run_jobs` run ``func(shared, job)`` for every job, in
this thread (``local="sync"`` or None) or as Dask tasks batched from their measured cost."""

from __future__ import annotations

import math
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from vaplan.errors import InputError, require
from vaplan.parallel._cluster import LOCAL, client, slots
from vaplan.parallel._shared import Ref, Shared
from vaplan.parallel._warm import COMPUTE_THREADS, compute_threads

__all__ = ["TASK_SECONDS", "imap", "run_jobs"]

#: seconds of work a batch of jobs aims at (one Dask task), see :func:`imap`.
TASK_SECONDS = 1.0


def _call(func: Callable, shared: Ref | None, jobs: list) -> tuple[list, float]:
    """What a Dask worker runs: a batch of consecutive jobs (the shared value from this process's
    cache) with numba on :data:`COMPUTE_THREADS` threads; the results and the seconds they took."""
    import time

    t0 = time.perf_counter()
    with compute_threads(COMPUTE_THREADS):
        if shared is None:
            out = [func(job) for job in jobs]
        else:
            value = shared.value()
            out = [func(value, job) for job in jobs]
    return out, time.perf_counter() - t0


class _Batches:
    """Consecutive jobs cut into Dask tasks: one job a task until a cost is measured, then about
    :data:`TASK_SECONDS` of work a task, but at most a quarter of what is left per worker thread
    (so the last tasks stay balanced)."""

    def __init__(self, n_jobs: int, slots: int):
        self.n_jobs, self.slots = n_jobs, slots
        self.next = 0  # the first job not yet submitted
        self.seconds, self.done = 0.0, 0  # measured work

    def measured(self, seconds: float, jobs: int) -> None:
        self.seconds += seconds
        self.done += jobs

    def take(self) -> tuple[int, int] | None:
        """The next batch ``[i0, i1)`` of jobs, or ``None`` when all are out."""
        if self.next >= self.n_jobs:
            return None
        size = 1
        if self.done:
            per_job = max(self.seconds / self.done, 1e-9)
            size = max(1, min(math.ceil(TASK_SECONDS / per_job), (self.n_jobs - self.next) // (4 * self.slots)))
        i0 = self.next
        self.next = min(self.n_jobs, i0 + size)
        return i0, self.next


def _in_this_thread(func: Callable, jobs: list, shared: Shared | None, threads: int | None,
                    progress: Callable[[int], None] | None) -> Iterator[tuple[int, Any]]:
    """The jobs one after the other here, numba on ``threads`` threads (None: as the caller has it)."""
    value = None if shared is None else shared.value()
    for i, job in enumerate(jobs):
        with compute_threads(threads):
            res = func(job) if shared is None else func(value, job)
        yield i, res
        if progress is not None:
            progress(i + 1)


def _on_cluster(c, func: Callable, jobs: list, shared: Shared | None, window: int | None,
                progress: Callable[[int], None] | None) -> Iterator[tuple[int, Any]]:
    """The jobs as Dask tasks on the client ``c``'s cluster, at most ``window`` in flight, yielded
    as they finish."""
    distributed = require("distributed", "dask")
    from vaplan.parallel._plugins import Install

    remote = plugin = None
    if shared is not None:
        # not Client.scatter: the active memory manager drops "superfluous" replicas of scattered
        # data between jobs, and the next job on that worker fetches it again
        plugin = Install(shared)
        c.register_plugin(plugin)
        remote = Ref(shared.key)
    batches = _Batches(len(jobs), slots(c))
    # _call runs numba on one thread per job, in-process threads too: two jobs' parallel regions at
    # once would each start an OpenMP team (2 x cores threads, spinning between regions)
    window = max(1, window or 2 * batches.slots + 2)
    prefix = f"vaplan-{getattr(func, '__name__', 'job').strip('_') or 'job'}-{uuid.uuid4().hex[:12]}"
    first: dict[str, int] = {}  # future key -> its first job

    def submit():
        batch = batches.take()
        if batch is None:
            return None
        i0, i1 = batch
        f = c.submit(_call, func, remote, jobs[i0:i1], key=f"{prefix}-{i0}", pure=False)
        first[f.key] = i0
        return f

    running = distributed.as_completed([f for f in (submit() for _ in range(window)) if f is not None],
                                       loop=c.loop)
    done = 0
    try:
        for f in running:
            out, seconds = f.result()
            i0 = first.pop(f.key)
            f.release()
            batches.measured(seconds, len(out))
            for k, res in enumerate(out):
                done += 1
                yield i0 + k, res
                if progress is not None:
                    progress(done)
            f = submit()
            if f is not None:
                running.add(f)
    finally:
        for f in list(running.futures) if hasattr(running, "futures") else ():
            f.cancel()
        if plugin is not None:
            c.unregister_worker_plugin(plugin.name)


def imap(func: Callable, jobs: Sequence[Any], *, shared: Shared | None = None, scheduler: str | None = None,
         local: str | None = "threads", workers: int | None = None, progress: Callable[[int], None] | None = None,
         window: int | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(i, func(shared.value(), jobs[i]))`` (or ``func(jobs[i])`` without ``shared``) as
    jobs finish.

    Consecutive jobs are batched into one Dask task once their cost is measured (the first
    ``window`` tasks hold one job each): a batch holds about :data:`TASK_SECONDS` of work, so the
    per-task overhead (measured 4-40 ms, see ``docs/analysis.md``) stays under ~5 %, but no more
    than a quarter of what is left per worker thread, so the last tasks stay balanced. Batching
    changes nothing in the results (each job is the same pure call). A task lost with its worker
    is rescheduled by Dask on another one, and each index is yielded exactly once.

    Parameters
    ----------
    func : callable
        The job function; it must be importable (module level) for processes and clusters.
    jobs : sequence
        The jobs' arguments.
    shared : Shared or None, default None
        Data every job needs, shipped once per worker (passed as ``func``'s first argument).
    scheduler : str or None, default None
        A Dask scheduler address (see :func:`client`).
    local : {"threads", "processes", "sync"} or None, default "threads"
        The local cluster's kind when there is no ``scheduler``; ``"sync"`` runs the jobs one after
        the other in this thread, numba on one thread (the sequential reference: one core, as each
        worker runs them); None runs them in this thread too, with numba's threads as they are (no
        Dask at all: a small sweep pays no cluster start-up).
    workers : int or None, default None
        Local workers.
    progress : callable or None, default None
        Called with the number of jobs done after each.
    window : int or None, default None
        Tasks in flight at most (default two per worker thread, plus two).

    Yields
    ------
    tuple of (int, object)
        ``(job index, result)`` in completion order.
    """
    jobs = list(jobs)
    if not jobs:
        return
    if not scheduler and local is not None and local not in LOCAL:
        raise InputError(f"local scheduler must be one of {', '.join(LOCAL)}, got {local!r}", place="--local")
    if not scheduler and (local in (None, "sync") or len(jobs) == 1):
        # a lone job of the other modes keeps numba's threads
        yield from _in_this_thread(func, jobs, shared, COMPUTE_THREADS if local == "sync" else None, progress)
        return
    with client(scheduler, local or "threads", workers) as c:
        yield from _on_cluster(c, func, jobs, shared, window, progress)


def run_jobs(func: Callable, jobs: Sequence[Any], *, shared: Shared | None = None, scheduler: str | None = None,
             local: str | None = "threads", workers: int | None = None, progress: Callable[[int], None] | None = None
             ) -> list:
    """``[func(job) for job in jobs]`` (``func(shared.value(), job)`` with ``shared``) on Dask.

    Parameters
    ----------
    func : callable
        The job function (module level for processes and clusters).
    jobs : sequence
        The jobs' arguments.
    shared : Shared or None, default None
        Data every job needs (see :func:`imap`).
    scheduler : str or None, default None
        A Dask scheduler address.
    local : {"threads", "processes", "sync"} or None, default "threads"
        The local cluster's kind (see :func:`imap`).
    workers : int or None, default None
        Local workers.
    progress : callable or None, default None
        Called with the number of jobs done.

    Returns
    -------
    list
        The results in job order.
    """
    jobs = list(jobs)
    out: list = [None] * len(jobs)
    for i, res in imap(func, jobs, shared=shared, scheduler=scheduler, local=local, workers=workers,
                       progress=progress):
        out[i] = res
    return out
