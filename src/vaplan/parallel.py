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
- ``local=None``: no Dask at all, the jobs one after the other in this thread with numba's threads
  as they are (what the CLI does without ``--scheduler``, ``--local`` or ``--workers``: a small
  sweep must not pay a cluster's start-up).

Why workers used to make sweeps slower (measured on the 3,000-node, K=20 task of the benchmark):
the task travelled as YAML text in *every* job and was parsed again wherever the per-process cache
missed: 14.6 s to write the YAML, 20.6 s to parse it, against 0.8 s of work per 250-sample chunk; in
threads the parse holds the GIL, so two threads parsing at once take twice as long; in fresh
processes the compiled kernels were loaded (or, without a cache, compiled: ~10 s) by the first job
of each process. So:

- the shared data is a :class:`Shared`: pickled once, addressed by its content hash, sent to each
  worker once (as a worker plugin, so workers that join or restart mid-sweep get it too; jobs
  carry only the key) and turned into a :class:`~vaplan.model.Task` once per process (0.35 CPU s
  for that task from its dict; the client's own Task is reused in-process);
- a worker plugin (:class:`WarmUp`) loads every compiled kernel from numba's on-disk cache
  (``cache=True``) on a tiny task when the worker starts, before the first job arrives;
- each job runs numba's parallel kernels on one thread (:data:`COMPUTE_THREADS`), in worker
  processes and in-process threads alike: the workers are the parallelism, nested thread pools
  would only oversubscribe the cores (the kernels are all ``nogil``, so in-process threads
  serialise only on the Python parts);
- worker processes keep glibc's dynamic malloc thresholds (:func:`restore_malloc`): the
  ``MALLOC_TRIM_THRESHOLD_`` a Dask nanny sets makes every large array fault its pages in again;
- consecutive jobs are batched into Dask tasks of about :data:`TASK_SECONDS` of measured work, so
  the per-task overhead stays under ~5 %;
- results stream back (``as_completed``) with at most ``window`` tasks in flight, so neither the
  client nor the cluster holds more than a few chunks' results at a time.

Results never depend on the number of workers: chunking is fixed by the caller (never by the
worker count), every chunk is seeded from its index, and results are combined in job order.
"""

from __future__ import annotations

import atexit
import hashlib
import math
import pickle
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from vaplan.errors import InputError, require

if TYPE_CHECKING:  # pragma: no cover - loaded on first use (module __getattr__)
    from vaplan._dask_plugins import WarmUp

__all__ = ["LOCAL", "Shared", "task_shared", "imap", "run_jobs", "client", "WarmUp", "warm_up", "shutdown",
           "received", "cpu_seconds", "LoopbackCluster", "dask_setup", "restore_malloc", "COMPUTE_THREADS", "TASK_SECONDS", "RECEIVED"]

LOCAL = ("threads", "processes", "sync")

#: numba threads per job run under Dask (the Dask workers are the parallelism).
COMPUTE_THREADS = 1

#: seconds of work a batch of jobs aims at (one Dask task), see :func:`imap`.
TASK_SECONDS = 1.0

#: content key -> how many times a :class:`Shared` payload was unpickled in this process.
RECEIVED: dict[str, int] = {}

_VALUES: OrderedDict[str, Any] = OrderedDict()  # content key -> built value, per process (LRU)
_MAX_VALUES = 8
_BUILD = threading.RLock()  # one build at a time: two threads must not parse the same task twice


def _qualname(fn) -> str:
    return "" if fn is None else f"{fn.__module__}.{fn.__qualname__}"


class Shared:
    """Data every job of a sweep needs, shipped once per worker and built once per process.

    ``payload`` (picklable) travels; ``build(payload)`` (a module-level function) runs on the
    worker the first time a job needs the value and is cached under the content hash ``key``.
    ``value=`` seeds this process's cache (the client's own object, so in-process runs build
    nothing).

    Parameters
    ----------
    payload : object
        The picklable data shipped to the workers.
    build : callable or None, default None
        ``build(payload)`` gives the value the jobs receive (None: the payload itself).
    value : object, optional
        This process's value, seeding its cache.
    """

    __slots__ = ("key", "build", "payload")

    def __init__(self, payload: Any, build: Callable[[Any], Any] | None = None, *, value: Any = None):
        self.payload = payload
        self.build = build
        blob = pickle.dumps((_qualname(build), payload), protocol=5)
        self.key = hashlib.blake2b(blob, digest_size=16).hexdigest()
        if value is not None:
            _remember(self.key, value)

    def __getstate__(self):
        return (self.key, self.build, self.payload)

    def __setstate__(self, state) -> None:
        self.key, self.build, self.payload = state
        with _BUILD:
            RECEIVED[self.key] = RECEIVED.get(self.key, 0) + 1

    def __dask_tokenize__(self):
        return ("vaplan.Shared", self.key)

    def value(self) -> Any:
        with _BUILD:
            if self.key in _VALUES:
                _VALUES.move_to_end(self.key)
                return _VALUES[self.key]
            v = self.payload if self.build is None else self.build(self.payload)
            _remember(self.key, v)
            return v


class Ref:
    """What a job carries instead of the shared data: its content key; the worker resolves it from
    the copy :class:`_Install` left in the process."""

    __slots__ = ("key",)

    def __init__(self, key: str):
        self.key = key

    def __getstate__(self):
        return self.key

    def __setstate__(self, key) -> None:
        self.key = key

    def value(self) -> Any:
        with _BUILD:
            if self.key in _VALUES:
                _VALUES.move_to_end(self.key)
                return _VALUES[self.key]
            shared = _PAYLOADS.get(self.key)
        if shared is None:  # pragma: no cover - the plugin reaches every worker before its jobs
            raise RuntimeError(f"shared data {self.key} is not installed on this worker")
        return shared.value()


_PAYLOADS: dict[str, Shared] = {}  # content key -> payload installed on this worker


def received() -> dict[str, int]:
    """How many times each :class:`Shared` payload arrived in this process (``client.run(received)``
    asks every worker: once per worker per sweep is the design)."""
    with _BUILD:
        return dict(RECEIVED)


def cpu_seconds() -> float:
    """User + system CPU seconds of this process so far (all its threads); ``client.run`` it to
    account for the workers' CPU (load-independent overhead measurements)."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _remember(key: str, value: Any) -> None:
    with _BUILD:
        _VALUES[key] = value
        _VALUES.move_to_end(key)
        while len(_VALUES) > _MAX_VALUES:
            _VALUES.popitem(last=False)


def _parse(doc: dict):
    from vaplan.model import parse_task

    return parse_task(doc, source="<shared task>", warn=False)


def task_shared(task) -> Shared:
    """A :class:`Shared` holding ``task`` for a sweep's jobs.

    It travels as the task's plain dict: a Task holds read-only mappings that do not pickle, and
    parsing the dict is ~15x faster than parsing the YAML text.

    Parameters
    ----------
    task : Task
        The task every job needs.

    Returns
    -------
    Shared
    """
    from vaplan.model import task_to_dict

    return Shared(task_to_dict(task), _parse, value=task)


# -- warm workers ---------------------------------------------------------------------------------
_WARM = False

_TINY = """
format: vaplan/1
name: warm-up
start: a
subtasks: {P1: one, P2: two}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9, p_ci: [0.8, 0.95]}], failure_cost: 10, n: 20},
      manual: {cost: 5, cost_ci: [4, 6], next: [{to: b, p: 1}]}}
  b: {subtask: P2, autonomous: {cost: 1, next: [{to: c, p: 0.7}, {to: g, p: 0.2}], failure_cost: 8, n: 10},
      manual: {cost: 3, next: [{to: c, p: 1}]}}
  c: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 0.8}], failure_cost: 5},
      manual: {cost: 2, next: [{to: g, p: 1}]}}
  g: {goal: true}
"""


#: glibc's mallopt parameters (malloc.h) and the values :func:`restore_malloc` sets: the largest
#: mmap threshold glibc's own dynamic rule reaches on 64-bit, and twice that as the trim threshold
#: (the same rule).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD = 32 << 20


def restore_malloc() -> bool:
    """Undo Dask's ``MALLOC_TRIM_THRESHOLD_`` in this process (glibc only); True if it was set.

    A Dask nanny starts its worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (to hand freed memory back
    to the OS at once). Setting it also turns off glibc's dynamic mmap threshold, so every array of
    more than 128 kB is a fresh ``mmap`` whose pages fault in again on first touch, and the Monte
    Carlo's per-batch draws cost far more CPU than in a plain process (measured in
    docs/analysis.md). This sets the thresholds glibc's dynamic rule would reach. Called by
    :func:`warm_up`, so by every worker vaplan warms, on any deployment."""
    import os
    import sys

    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD))


def warm_up() -> None:
    """Load every compiled kernel of the analysis paths (from numba's on-disk cache when it exists)
    by running them once on a tiny task; once per process."""
    global _WARM
    if _WARM:
        return
    with _BUILD:
        if _WARM:
            return
        restore_malloc()
        from vaplan.analysis.sensitivity import sensitivity
        from vaplan.analysis.uncertainty import uncertainty
        from vaplan.model import loads_task
        from vaplan.planners import levels, optimum
        from vaplan.sim import runner  # noqa: F401 - the executive's modules, for simulate's jobs

        t = loads_task(_TINY, source="<warm-up>")
        with _compute_threads(COMPUTE_THREADS):
            levels(t)
            optimum(t)
            uncertainty(t, samples=4)
            sensitivity(t)
        _WARM = True


def dask_setup(worker=None) -> None:
    """Dask preload hook: ``dask worker --preload vaplan.parallel`` runs :func:`warm_up` while the
    worker starts, before it registers with the scheduler, so a cluster's workers are warm before
    the first client connects (the :class:`WarmUp` plugin then finds nothing left to do).

    Parameters
    ----------
    worker : distributed.Worker or None, default None
        The starting worker (Dask passes it; unused).
    """
    warm_up()


def __getattr__(name: str):
    # the worker plugins subclass distributed's WorkerPlugin, so they load with Dask, not with this module
    if name == "WarmUp":
        from vaplan._dask_plugins import WarmUp

        return WarmUp
    raise AttributeError(f"module 'vaplan.parallel' has no attribute {name!r}")


@contextmanager
def _compute_threads(n: int | None):
    """numba's parallel kernels on ``n`` threads in this thread for the block (None: unchanged),
    restoring the previous setting afterwards."""
    if n is None:
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _call(func: Callable, shared: Ref | None, jobs: list) -> tuple[list, float]:
    """What a Dask worker runs: a batch of consecutive jobs (the shared value from this process's
    cache) with numba on :data:`COMPUTE_THREADS` threads; the results and the seconds they took."""
    import time

    t0 = time.perf_counter()
    with _compute_threads(COMPUTE_THREADS):
        if shared is None:
            out = [func(job) for job in jobs]
        else:
            value = shared.value()
            out = [func(value, job) for job in jobs]
    return out, time.perf_counter() - t0


# -- clients ---------------------------------------------------------------------------------------
#: Dask settings of the local clusters (and the recipe's ``dask worker``/``dask scheduler``, see
#: docs/analysis.md): no statistical profiler sampling every worker thread every 10 ms, a 100 ms
#: event-loop watchdog tick (not 20 ms), a slower host-wide system monitor without disk
#: counters; measured, the defaults cost more CPU than the scheduling itself.
LEAN = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "100ms",
        "distributed.admin.system-monitor.disk": False,
        "distributed.admin.system-monitor.interval": "2s",
        # Dask's default without MALLOC_TRIM_THRESHOLD_ (see restore_malloc); the nanny would also
        # leave it in this process's environment, for every subprocess it starts later
        "distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1,
                                                "OPENBLAS_NUM_THREADS": 1}}

_CLUSTERS: dict[tuple[str, int], Any] = {}
_CLUSTER_LOCK = threading.Lock()


def _default_workers() -> int:
    import os

    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def _local_client(local: str, workers: int | None):
    """A client of this session's local cluster of that kind and size (started on first use)."""
    distributed = require("distributed", "dask")
    import logging

    from vaplan._dask_plugins import WarmUp, _DieWithParent

    n = workers or _default_workers()
    with _CLUSTER_LOCK:
        hit = _CLUSTERS.get((local, n))
        if hit is not None and hit.status == "running":
            return hit
        # no dashboard; the scheduler's HTTP endpoint on a free loopback port (not 8787)
        quiet = {"dashboard_address": None, "silence_logs": logging.ERROR,
                 "scheduler_kwargs": {"dashboard": False, "dashboard_address": "127.0.0.1:0"}}
        import dask

        with dask.config.set(LEAN):
            if local == "processes":
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   host="127.0.0.1", **quiet)
            else:
                cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=n, processes=False,
                                                   **quiet)
        c = distributed.Client(cluster, set_as_default=False)
        if local == "processes":
            import os

            c.register_plugin(_DieWithParent(os.getpid()))
        c.register_plugin(WarmUp())
        c._vaplan_cluster = cluster
        _CLUSTERS[(local, n)] = c
        return c


def shutdown() -> None:
    """Close the local clusters this session started (also run at interpreter exit)."""
    with _CLUSTER_LOCK:
        items = list(_CLUSTERS.values())
        _CLUSTERS.clear()
    for c in items:
        cluster = getattr(c, "_vaplan_cluster", None)
        try:
            c.close()
            if cluster is not None:
                cluster.close()
        except Exception:  # noqa: BLE001 - best effort at exit  # pragma: no cover
            pass


def _at_exit() -> None:
    import logging

    logging.disable(logging.CRITICAL)  # the streams may be closed already (e.g. under pytest)
    shutdown()


atexit.register(_at_exit)


@contextmanager
def client(scheduler: str | None = None, local: str = "threads", workers: int | None = None):
    """A ``distributed.Client`` (a context manager).

    Parameters
    ----------
    scheduler : str or None, default None
        A Dask scheduler address to connect to (the client is closed afterwards, the cluster keeps
        running); None uses this session's local cluster.
    local : {"threads", "processes"}, default "threads"
        The kind of local cluster.
    workers : int or None, default None
        Local workers (default: the CPUs this process may use).

    Yields
    ------
    distributed.Client

    Raises
    ------
    vaplan.errors.InputError
        When the scheduler cannot be reached or ``local`` is unknown.
    """
    if scheduler:
        distributed = require("distributed", "dask")
        import dask

        from vaplan._dask_plugins import WarmUp

        timeout = dask.config.get("distributed.comm.timeouts.connect", "30s")
        try:
            c = distributed.Client(scheduler, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot reach the Dask scheduler: {exc}", place="--scheduler") from None
        try:
            c.register_plugin(WarmUp())
            yield c
        finally:
            c.close()
        return
    if local not in ("threads", "processes"):
        raise InputError(f"local scheduler must be one of {', '.join(LOCAL)}, got {local!r}", place="--local")
    yield _local_client(local, workers)


def _slots(c) -> int:
    return max(1, sum(c.nthreads().values()))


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
        The local cluster's kind when there is no ``scheduler``; ``"sync"`` and None run the jobs
        in this thread (``"sync"`` with numba on one thread, None with its threads unchanged).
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
        # sync is the sequential reference: one job after the other on one core, as each worker
        # runs them; a lone job of the other modes keeps numba's threads
        value = None if shared is None else shared.value()
        for i, job in enumerate(jobs):
            with _compute_threads(COMPUTE_THREADS if local == "sync" else None):
                res = func(job) if shared is None else func(value, job)
            yield i, res
            if progress is not None:
                progress(i + 1)
        return
    distributed = require("distributed", "dask")
    from vaplan._dask_plugins import _Install

    with client(scheduler, local, workers) as c:
        remote = None
        if shared is not None:
            # not Client.scatter: the active memory manager drops "superfluous" replicas of
            # scattered data between jobs, and the next job on that worker fetches it again
            plugin = _Install(shared)
            c.register_plugin(plugin)
            remote = Ref(shared.key)
        slots = _slots(c)
        # _call runs numba on one thread per job, in-process threads too: two jobs' parallel
        # regions at once would each start an OpenMP team (2 x cores threads, spinning between
        # regions)
        window = max(1, window or 2 * slots + 2)
        token = uuid.uuid4().hex[:12]
        name = getattr(func, "__name__", "job").strip("_") or "job"
        index: dict[str, int] = {}
        nxt = 0
        cost = [0.0, 0]  # measured seconds, jobs

        def submit():
            nonlocal nxt
            if nxt >= len(jobs):
                return None
            b = 1
            if cost[1]:
                per_job = max(cost[0] / cost[1], 1e-9)
                b = max(1, min(math.ceil(TASK_SECONDS / per_job), (len(jobs) - nxt) // (4 * slots)))
            i0, nxt = nxt, min(len(jobs), nxt + b)
            f = c.submit(_call, func, remote, jobs[i0:nxt], key=f"vaplan-{name}-{token}-{i0}",
                         pure=False)
            index[f.key] = i0
            return f

        first = [f for f in (submit() for _ in range(window)) if f is not None]
        running = distributed.as_completed(first, loop=c.loop)
        done = 0
        try:
            for f in running:
                out, seconds = f.result()
                i0 = index.pop(f.key)
                f.release()
                cost[0] += seconds
                cost[1] += len(out)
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
            if remote is not None:
                c.unregister_worker_plugin(plugin.name)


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


# -- a real cluster on this machine (tests, benchmarks, trying the multi-machine recipe) --------
class LoopbackCluster:
    """``dask scheduler`` and ``dask worker`` subprocesses on 127.0.0.1, exactly as on several
    machines (one thread per worker, warmed by ``--preload vaplan.parallel``, no nanny: a killed
    worker stays dead). ``grow(n)`` starts
    workers until ``n`` are alive; :meth:`close` stops them all. A context manager."""

    def __init__(self, workers: int = 0, *, logdir=None, timeout: float = 120.0):
        import json
        import pathlib
        import sys
        import tempfile
        import time

        self._bin = pathlib.Path(sys.executable).parent / "dask"
        self.logdir = pathlib.Path(logdir or tempfile.mkdtemp(prefix="vaplan-dask-"))
        self.timeout = timeout
        self.workers: list = []
        sched_file = self.logdir / "scheduler.json"
        self.scheduler = self._start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(sched_file)], "scheduler.log")
        t0 = time.monotonic()
        try:
            while not sched_file.exists() or not sched_file.read_text().strip():
                if self.scheduler.poll() is not None:
                    raise RuntimeError((self.logdir / "scheduler.log").read_text()[-2000:])
                if time.monotonic() - t0 > timeout:
                    raise RuntimeError("the Dask scheduler did not start")
                time.sleep(0.1)
            self.address = json.loads(sched_file.read_text())["address"]
            distributed = require("distributed", "dask")
            self.client = distributed.Client(self.address, timeout="30s", set_as_default=False)
            if workers:
                self.grow(workers)
        except BaseException:
            self.close()
            raise

    def _start(self, args: list[str], log: str):
        import os
        import subprocess

        env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
        with open(self.logdir / log, "wb") as fh:  # the child keeps its own copy of the descriptor
            return subprocess.Popen([str(self._bin), *args], stdout=subprocess.DEVNULL, stderr=fh,
                                    start_new_session=True, env=env)

    def grow(self, n: int) -> None:
        """Start workers until ``n`` are alive and wait until they have registered."""
        while sum(p.poll() is None for p in self.workers) < n:
            self.workers.append(self._start(["worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                                             "--no-dashboard", "--no-nanny", "--preload", "vaplan.parallel"],
                                            f"worker{len(self.workers)}.log"))
        self.client.wait_for_workers(n, timeout=self.timeout)

    def pids(self) -> dict[str, int]:
        """Worker address -> process id."""
        import os

        return self.client.run(os.getpid)

    def close(self) -> None:
        import os
        import signal
        import subprocess

        client = getattr(self, "client", None)
        if client is not None:
            client.close()
        for p in reversed([self.scheduler, *self.workers]):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait(5)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
