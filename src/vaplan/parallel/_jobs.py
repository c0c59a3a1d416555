"""The job helpers: :func:`imap` and :func:`run_jobs` run ``func(shared, job)`` for every job, in
this thread (``local="sync"`` or None) or as Dask tasks batched from their measured cost."""

from __future__ import annotations

import math
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from vaplan._checks import check_choice
from vaplan.errors import require
from vaplan.parallel._cluster import (
    LOCAL,
    _local_client,
    client,
    cores,
    joined,
    running_local,
    slots,
)
from vaplan.parallel._shared import Ref, Shared
from vaplan.parallel._warm import COMPUTE_THREADS, compute_threads

__all__ = ["TASK_SECONDS", "WORKER_START_CPU", "START", "imap", "run_jobs", "pays_off"]

#: seconds of work a batch of jobs aims at (one Dask task), see :func:`imap`.
TASK_SECONDS = 1.0

#: CPU seconds a local worker process takes to start, on top of its first job's own set-up:
#: Python, ``distributed`` and vaplan imported, the registered warm-ups' kernels loaded from numba's
#: cache (measured 0.6-0.9 s wall a worker on a quiet 2-core machine, ``docs/analysis.md``); the
#: decision of ``start="auto"`` (:func:`pays_off`) charges this much per worker.
WORKER_START_CPU = 1.0

#: the ways :func:`imap` may start this session's local process cluster (its ``start``)
START = ("now", "share", "auto")


def _call(func: Callable, shared: Ref | None, jobs: list) -> tuple[list, float, int]:
    """What a Dask worker runs: a batch of consecutive jobs (the shared value from this process's
    cache) with numba on :data:`COMPUTE_THREADS` threads; the results, the seconds they took and
    the worker's process id."""
    import os
    import time

    t0 = time.perf_counter()
    with compute_threads(COMPUTE_THREADS):
        if shared is None:
            out = [func(job) for job in jobs]
        else:
            value = shared.value()
            out = [func(value, job) for job in jobs]
    return out, time.perf_counter() - t0, os.getpid()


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

    def take_one(self) -> int | None:
        """The next single job (the client's own share), or ``None`` when all are out."""
        if self.next >= self.n_jobs:
            return None
        self.next += 1
        return self.next - 1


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
            out, seconds, _ = f.result()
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


def pays_off(remaining: int, wall: float, cpu: float, *, workers: int, cores: int, setup: float = 0.0,
             share: float = 1.0, start_cpu: float = WORKER_START_CPU) -> bool:
    """Whether starting ``workers`` local worker processes finishes ``remaining`` jobs sooner than
    running them in this process, from one job measured here.

    Here the jobs take ``remaining * wall``. A job's CPU seconds on one thread are at most
    ``one = 1.05 * max(cpu, share * wall)`` (its CPU seconds here, the threads' waiting included,
    or its wall time without the load; 5 % for Dask), and a worker gets the ``share`` of a core
    that this process's runnable threads got. With the workers, their start-ups and each one's
    first-job set-up take ``workers * (start_cpu + setup)`` CPU seconds from the ``cores``
    (this process's jobs go on meanwhile, slowed by as much), then ``min(workers, cores)``
    workers run a job each in ``one / share``, and one job more for the tail. Every estimate leans
    towards this process, so workers are started only when they pay off with room to spare.

    Parameters
    ----------
    remaining : int
        Jobs not yet run.
    wall, cpu : float
        One job's wall and CPU seconds in this process (numba on all its threads).
    workers : int
        Worker processes to start.
    cores : int
        The CPUs this process and the workers share.
    setup : float, default 0.0
        CPU seconds a process's first job takes beyond the others (kernels loaded, per-task
        caches built).
    share : float, default 1.0
        The part of the time this process's threads were on a CPU while they could run (1 on a
        quiet machine; about cores / load on a busy one).
    start_cpu : float, default :data:`WORKER_START_CPU`
        CPU seconds a worker takes to start.

    Returns
    -------
    bool

    Examples
    --------
    >>> from vaplan.parallel import pays_off
    >>> pays_off(6, 0.41, 0.62, workers=2, cores=2, setup=0.3)
    False
    >>> pays_off(60, 0.41, 0.62, workers=2, cores=2, setup=0.3)
    True
    """
    if remaining <= 0 or workers <= 0 or cores <= 0:
        return False
    share = min(max(share, 0.05), 1.0)
    one = 1.05 * max(cpu, share * wall)
    here = remaining * wall
    there = (workers * (start_cpu + max(setup, 0.0)) / cores + remaining * one / min(workers, cores) + one) / share
    return there < here


def _on_cpu() -> tuple[int, int]:
    """Nanoseconds this process's threads have run and have waited to run (Linux's per-thread
    schedstat; zeros where there is none)."""
    import os

    ran = waited = 0
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return 0, 0
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as fh:
                a, b, *_ = fh.read().split()
        except (OSError, ValueError):
            continue
        ran += int(a)
        waited += int(b)
    return ran, waited


def _measured(func: Callable, jobs: list, value: Any, shared: Shared | None, progress, count: int):
    """The first ``count`` jobs here as the in-process run has them (numba's threads as they are),
    each timed: yields ``(i, result)`` and finally ``None, [(wall, cpu, share), ...]``."""
    import time

    times = []
    for i in range(count):
        r0, q0 = _on_cpu()
        w0, c0 = time.perf_counter(), time.process_time()
        res = func(jobs[i]) if shared is None else func(value, jobs[i])
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        r1, q1 = _on_cpu()
        ran, waited = max(r1 - r0, 0), max(q1 - q0, 0)
        times.append((wall, cpu, ran / (ran + waited) if ran + waited > 0 else 1.0))
        yield i, res
        if progress is not None:
            progress(i + 1)
    yield None, times


def _auto(func: Callable, jobs: list, shared: Shared | None, workers: int | None, window: int | None,
          progress: Callable[[int], None] | None, start: str) -> Iterator[tuple[int, Any]]:
    """``local="processes"`` with ``start="share"`` or ``"auto"`` (see :func:`imap`)."""
    c = running_local("processes", workers)
    if c is not None:  # started before: the jobs go to its workers at once
        yield from _on_cluster(c, func, jobs, shared, window, progress)
        return
    value = None if shared is None else shared.value()
    first = 0
    if start == "auto":
        times: list = []
        for i, res in _measured(func, jobs, value, shared, progress, min(2, len(jobs))):
            if i is None:
                times = res
            else:
                yield i, res
        first = len(times)
        (_, c_first, _), (wall, cpu, share) = times[0], times[-1]
        n = workers or cores()
        if not pays_off(len(jobs) - first, wall, cpu, workers=n, cores=cores(), setup=c_first - cpu,
                        share=share):
            for i, res in _in_this_thread(func, jobs[first:], shared, None, None):
                yield first + i, res
                if progress is not None:
                    progress(first + i + 1)
            return
    import importlib.util

    if importlib.util.find_spec("distributed") is None:
        require("distributed", "dask")  # the usual error (the thread below would only re-raise it)
    yield from _sharing(_Starting(workers), func, jobs, first, shared, value, window, progress, workers or cores())


class _Starting:
    """This session's local process cluster started in a background thread (importing
    ``distributed`` and starting the scheduler take this process ~0.5 s it computes jobs in
    meanwhile); :meth:`get` is its client once there (None before), re-raising a failed start."""

    def __init__(self, workers: int | None):
        import threading

        self.client: Any = None
        self.error: BaseException | None = None
        # not a daemon: at exit the interpreter waits for it, then closes the cluster it started
        self.thread = threading.Thread(target=self._run, args=(workers,), name="vaplan-cluster-start")
        self.thread.start()

    def _run(self, workers: int | None) -> None:
        try:
            self.client = _local_client("processes", workers, wait=False)
        except BaseException as exc:  # noqa: BLE001 - re-raised by get() in the caller's thread
            self.error = exc

    def get(self):
        if self.error is not None:
            raise self.error
        return self.client


def _sharing(starting: _Starting, func: Callable, jobs: list, first: int, shared: Shared | None, value: Any,
             window: int | None, progress: Callable[[int], None] | None, workers: int
             ) -> Iterator[tuple[int, Any]]:
    """Work-sharing while the workers start: this process runs the next job itself (numba on the
    cores no worker has proved busy: one fewer per worker that has returned a result) whenever no
    worker result is waiting, and hands jobs to the workers that have joined (at most ``window``
    tasks in flight, default two per joined worker plus two), all from the same queue in job
    order; jobs ``[0, first)`` are done already. Each index is yielded once."""
    import time

    distributed = require("distributed", "dask")
    from vaplan.parallel._plugins import Install

    n_cores = cores()
    batches = _Batches(len(jobs), workers)
    batches.next = first
    prefix = f"vaplan-{getattr(func, '__name__', 'job').strip('_') or 'job'}-{uuid.uuid4().hex[:12]}"
    first_of: dict[str, int] = {}
    c: Any = None  # the client, once the background start has made it
    running: Any = None  # distributed.as_completed over the tasks in flight
    remote: Ref | None = None
    plugin: Any = None
    helping: set[int] = set()  # the workers (process ids) that have returned a result
    inflight, done = 0, first
    try:
        while True:
            if c is None:
                c = starting.get()
                if c is not None:
                    running = distributed.as_completed(loop=c.loop)
                    if shared is not None:
                        plugin = Install(shared)
                        c.register_plugin(plugin)  # reaches every worker when it joins, before its first job
                        remote = Ref(shared.key)
            up = joined(c) if c is not None else 0
            while up and inflight < (window or 2 * up + 2):
                batch = batches.take()
                if batch is None:
                    break
                i0, i1 = batch
                f = c.submit(_call, func, remote, jobs[i0:i1], key=f"{prefix}-{i0}", pure=False)
                first_of[f.key] = i0
                running.add(f)
                inflight += 1
            ready = running.next_batch(block=False) if inflight else []
            if not ready:
                threads = n_cores - min(len(helping), up)
                i = batches.take_one() if threads > 0 else None
                if i is not None:
                    with compute_threads(threads if helping else None):
                        res = func(jobs[i]) if shared is None else func(value, jobs[i])
                    done += 1
                    yield i, res
                    if progress is not None:
                        progress(done)
                    continue
                if not inflight:
                    if batches.next >= len(jobs):
                        break
                    time.sleep(0.02)  # every core proved busy, no worker joined: only while one
                    continue           # restarts
                ready = [next(running)]
            for f in ready:
                out, seconds, pid = f.result()
                i0 = first_of.pop(f.key)
                f.release()
                inflight -= 1
                helping.add(pid)
                batches.measured(seconds, len(out))
                for k, res in enumerate(out):
                    done += 1
                    yield i0 + k, res
                    if progress is not None:
                        progress(done)
    finally:
        for f in list(running.futures) if running is not None and hasattr(running, "futures") else ():
            f.cancel()
        if plugin is not None and c is not None:
            c.unregister_worker_plugin(plugin.name)


def imap(func: Callable, jobs: Sequence[Any], *, shared: Shared | None = None, scheduler: str | None = None,
         local: str | None = "threads", workers: int | None = None, progress: Callable[[int], None] | None = None,
         window: int | None = None, start: str = "now") -> Iterator[tuple[int, Any]]:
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
    start : {"now", "share", "auto"}, default "now"
        How ``local="processes"`` starts this session's cluster when it does not run yet:
        ``"now"`` starts it and waits for every worker; ``"share"`` returns as soon as its
        scheduler runs and computes jobs here while the workers start, handing jobs to each as it
        joins (work-sharing, :func:`_sharing`); ``"auto"`` runs the first two jobs here as the
        in-process run does and starts the workers (work-sharing) only if :func:`pays_off` says so
        from the second job's measured time, else runs the rest here. A cluster already running
        gets the jobs at once in every mode. The results are the same in every mode.

    Yields
    ------
    tuple of (int, object)
        ``(job index, result)`` in completion order.
    """
    jobs = list(jobs)
    if not jobs:
        return
    if not scheduler and local is not None and local not in LOCAL:
        check_choice(local, "local scheduler", LOCAL, place="--local")
    if start not in START:
        check_choice(start, "start", START, place="start")
    if not scheduler and (local in (None, "sync") or len(jobs) == 1):
        # a lone job of the other modes keeps numba's threads
        yield from _in_this_thread(func, jobs, shared, COMPUTE_THREADS if local == "sync" else None, progress)
        return
    if not scheduler and local == "processes" and start != "now":
        yield from _auto(func, jobs, shared, workers, window, progress, start)
        return
    with client(scheduler, local or "threads", workers) as c:
        yield from _on_cluster(c, func, jobs, shared, window, progress)


def run_jobs(func: Callable, jobs: Sequence[Any], *, shared: Shared | None = None, scheduler: str | None = None,
             local: str | None = "threads", workers: int | None = None, progress: Callable[[int], None] | None = None,
             start: str = "now") -> list:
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
    start : {"now", "share", "auto"}, default "now"
        How a local process cluster starts (see :func:`imap`).

    Returns
    -------
    list
        The results in job order.
    """
    jobs = list(jobs)
    out: list = [None] * len(jobs)
    for i, res in imap(func, jobs, shared=shared, scheduler=scheduler, local=local, workers=workers,
                       progress=progress, start=start):
        out[i] = res
    return out
