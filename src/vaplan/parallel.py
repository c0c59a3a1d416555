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
- ``local="sync"``: the jobs one after the other in this thread (the sequential reference).

Why workers used to make sweeps slower (measured on the 3,000-node, K=20 task of the benchmark):
the task travelled as YAML text in *every* job and was parsed again wherever the per-process cache
missed: 14.6 s to write the YAML, 20.6 s to parse it, against 0.8 s of work per 250-sample chunk; in
threads the parse holds the GIL, so two threads parsing at once take twice as long; in fresh
processes the compiled kernels were loaded (or, without a cache, compiled: ~10 s) by the first job
of each process. So:

- the shared data is a :class:`Shared`: pickled once, addressed by its content hash, sent to each
  worker once (as a worker plugin, so workers that join or restart mid-sweep get it too; jobs
  carry only the key) and turned into a :class:`~vaplan.model.Task` once per process (1.4 s for
  that task from its dict; the client's own Task is reused in-process);
- a worker plugin (:class:`WarmUp`) loads every compiled kernel from numba's on-disk cache
  (``cache=True``) on a tiny task when the worker starts, before the first job arrives;
- each job runs numba's parallel kernels on one thread (:data:`COMPUTE_THREADS`): the workers are
  the parallelism, nested thread pools would only oversubscribe the cores;
- results stream back (``as_completed``) with at most ``window`` jobs in flight, so neither the
  client nor the cluster holds more than a few chunks' results at a time.

Results never depend on the number of workers: chunking is fixed by the caller (never by the
worker count), every chunk is seeded from its index, and results are combined in job order.
"""

from __future__ import annotations

import atexit
import hashlib
import pickle
import threading
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from vaplan.errors import InputError, require

__all__ = ["LOCAL", "Shared", "task_shared", "imap", "run_jobs", "client", "WarmUp", "warm_up", "shutdown",
           "received", "COMPUTE_THREADS", "RECEIVED"]

LOCAL = ("threads", "processes", "sync")

#: numba threads per job run under Dask (the Dask workers are the parallelism).
COMPUTE_THREADS = 1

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
    """A :class:`Shared` holding ``task`` (as its plain dict: a Task holds read-only mappings that
    do not pickle; parsing the dict is ~15x faster than parsing the YAML text)."""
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


def warm_up() -> None:
    """Load every compiled kernel of the analysis paths (from numba's on-disk cache when it exists)
    by running them once on a tiny task; once per process."""
    global _WARM
    if _WARM:
        return
    with _BUILD:
        if _WARM:
            return
        _one_thread()
        from vaplan.analysis.sensitivity import sensitivity
        from vaplan.analysis.uncertainty import uncertainty
        from vaplan.model import loads_task
        from vaplan.planners import levels, optimum

        t = loads_task(_TINY, source="<warm-up>")
        levels(t)
        optimum(t)
        uncertainty(t, samples=4)
        sensitivity(t)
        _WARM = True


try:  # the plugin base class; vaplan works without distributed (sync runs)
    from distributed.diagnostics.plugin import WorkerPlugin as _PluginBase
except ImportError:  # pragma: no cover - distributed is a declared dependency of the dask extra
    _PluginBase = object


class WarmUp(_PluginBase):
    """Dask worker plugin: :func:`warm_up` once when a worker (or a restarted one) starts."""

    idempotent = True
    name = "vaplan-warm-up"

    def setup(self, worker=None) -> None:
        warm_up()


class _Install(_PluginBase):
    """Worker plugin carrying one :class:`Shared`: the scheduler sends it to every worker once,
    including workers that join or restart later; removed again when the sweep ends."""

    idempotent = True

    def __init__(self, shared: Shared):
        self.shared = shared
        self.name = f"vaplan-shared-{shared.key}"

    def setup(self, worker=None) -> None:
        with _BUILD:
            _PAYLOADS[self.shared.key] = self.shared

    def teardown(self, worker=None) -> None:
        with _BUILD:
            _PAYLOADS.pop(self.shared.key, None)


def _one_thread() -> None:
    if COMPUTE_THREADS:
        import numba

        numba.set_num_threads(min(COMPUTE_THREADS, numba.config.NUMBA_NUM_THREADS))


def _call(func: Callable, shared: Ref | None, job: Any) -> Any:
    """What a Dask worker runs: one job, the shared value from this process's cache."""
    _one_thread()
    return func(job) if shared is None else func(shared.value(), job)


# -- clients ---------------------------------------------------------------------------------------
_CLUSTERS: dict[tuple[str, int], Any] = {}
_CLUSTER_LOCK = threading.Lock()


def _default_workers() -> int:
    import os

    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def _local_client(local: str, workers: int | None):
    """A client of this session's local cluster of that kind and size (started on first use)."""
    distributed = require("distributed", "dask")
    import logging

    n = workers or _default_workers()
    with _CLUSTER_LOCK:
        hit = _CLUSTERS.get((local, n))
        if hit is not None and hit.status == "running":
            return hit
        # no dashboard; the scheduler's HTTP endpoint on a free loopback port (not 8787)
        quiet = {"dashboard_address": None, "silence_logs": logging.ERROR,
                 "scheduler_kwargs": {"dashboard": False, "dashboard_address": "127.0.0.1:0"}}
        if local == "processes":
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                               host="127.0.0.1", **quiet)
        else:
            cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=n, processes=False, **quiet)
        c = distributed.Client(cluster, set_as_default=False)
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
    """A ``distributed.Client``: connected to ``scheduler`` (closed afterwards, the cluster keeps
    running) or to this session's local cluster (``local`` ``threads`` or ``processes``)."""
    if scheduler:
        distributed = require("distributed", "dask")
        import dask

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
         local: str = "threads", workers: int | None = None, progress: Callable[[int], None] | None = None,
         window: int | None = None) -> Iterator[tuple[int, Any]]:
    """Yield ``(i, func(shared.value(), jobs[i]))`` (or ``func(jobs[i])`` without ``shared``) as
    jobs finish, in completion order; ``progress(done)`` after each.

    At most ``window`` jobs (default two per worker thread, plus two) are submitted at a time;
    a job lost with its worker is rescheduled by Dask on another worker, and each index is
    yielded exactly once. ``func`` must be importable (module level) for processes and clusters.
    """
    jobs = list(jobs)
    if not jobs:
        return
    if not scheduler and local not in LOCAL:
        raise InputError(f"local scheduler must be one of {', '.join(LOCAL)}, got {local!r}", place="--local")
    if not scheduler and (local == "sync" or len(jobs) == 1):
        value = None if shared is None else shared.value()
        for i, job in enumerate(jobs):
            yield i, (func(job) if shared is None else func(value, job))
            if progress is not None:
                progress(i + 1)
        return
    distributed = require("distributed", "dask")
    with client(scheduler, local, workers) as c:
        remote = None
        if shared is not None:
            # not Client.scatter: the active memory manager drops "superfluous" replicas of
            # scattered data between jobs, and the next job on that worker fetches it again
            plugin = _Install(shared)
            c.register_plugin(plugin)
            remote = Ref(shared.key)
        window = max(1, window or 2 * _slots(c) + 2)
        token = uuid.uuid4().hex[:12]
        name = getattr(func, "__name__", "job").strip("_") or "job"
        index: dict[str, int] = {}
        todo = iter(enumerate(jobs))

        def submit():
            nxt = next(todo, None)
            if nxt is None:
                return None
            i, job = nxt
            f = c.submit(_call, func, remote, job, key=f"vaplan-{name}-{token}-{i}", pure=False)
            index[f.key] = i
            return f

        first = [f for f in (submit() for _ in range(window)) if f is not None]
        running = distributed.as_completed(first, loop=c.loop)
        done = 0
        try:
            for f in running:
                res = f.result()
                i = index.pop(f.key)
                f.release()
                done += 1
                yield i, res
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
             local: str = "threads", workers: int | None = None, progress: Callable[[int], None] | None = None
             ) -> list:
    """``[func(job) for job in jobs]`` (``func(shared.value(), job)`` with ``shared``) on Dask, in
    job order (see :func:`imap`)."""
    jobs = list(jobs)
    out: list = [None] * len(jobs)
    for i, res in imap(func, jobs, shared=shared, scheduler=scheduler, local=local, workers=workers,
                       progress=progress):
        out[i] = res
    return out
