"""The clusters' lifecycle: clients of an existing cluster, this session's local clusters (started
once, reused, closed at exit), and a real loopback cluster of ``dask`` subprocesses."""

from __future__ import annotations

import atexit
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from vaplan._checks import check_choice
from vaplan.errors import InputError, require

__all__ = ["LOCAL", "LEAN", "client", "shutdown", "slots", "running_local", "joined", "cores", "LoopbackCluster"]

#: the local modes of :func:`vaplan.parallel.imap`
LOCAL = ("threads", "processes", "sync")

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


def _local_client(local: str, workers: int | None, *, wait: bool = True):
    """A client of this session's local cluster of that kind and size (started on first use).

    ``wait=False`` returns as soon as the scheduler runs: the worker processes start in the
    background and join as they come up (the registered plugins reach each one before its first
    job), so the caller can compute meanwhile (see :func:`vaplan.parallel.imap`'s ``start``)."""
    require("distributed", "dask")
    from vaplan.parallel._plugins import WarmUp

    n = workers or _default_workers()
    with _CLUSTER_LOCK:
        c = _CLUSTERS.get((local, n))
        if c is not None and c.status == "running":
            c.register_plugin(WarmUp())  # warm-ups registered since it started
        else:
            c = _start(local, n)
    if wait and local == "processes":
        _wait_for(c, n)
    return c


def _start(local: str, n: int):
    """Start this session's local cluster (under the lock): the scheduler, its plugins, and for
    processes the ``n`` workers in the cluster's event loop (not waited for)."""
    import logging

    import dask
    import distributed

    from vaplan.parallel._plugins import DieWithParent, WarmUp

    # no dashboard; the scheduler's HTTP endpoint on a free loopback port (not 8787)
    quiet = {"dashboard_address": None, "silence_logs": logging.ERROR,
             "scheduler_kwargs": {"dashboard": False, "dashboard_address": "127.0.0.1:0"}}
    with dask.config.set(LEAN):
        if local == "processes":
            from distributed.worker_memory import parse_memory_limit

            from vaplan.parallel._plugins import LeanNanny

            # the scheduler first, the workers below, once the plugins are registered: every
            # worker gets DieWithParent and WarmUp when it joins, before any job
            cluster = distributed.LocalCluster(n_workers=0, threads_per_worker=1, processes=True,
                                               host="127.0.0.1", worker_class=LeanNanny,
                                               memory_limit=parse_memory_limit(
                                                   "auto", 1, n, logger=logging.getLogger("distributed")),
                                               **quiet)
        else:
            cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=n, processes=False, **quiet)
    c = distributed.Client(cluster, set_as_default=False)
    if local == "processes":
        import os

        c.register_plugin(DieWithParent(os.getpid()))
    c.register_plugin(WarmUp())
    c._vaplan_cluster = cluster
    if not _CLUSTERS:
        atexit.unregister(_at_exit)
        atexit.register(_at_exit)  # closes the clusters at exit, before distributed's own handlers
    _CLUSTERS[(local, n)] = c
    if local == "processes":
        cluster.scale(n)  # returns at once; the workers start in the cluster's event loop
    return c


#: seconds :func:`client` waits for a local process cluster's workers before giving up
START_TIMEOUT = 300.0


def _wait_for(c, n: int) -> None:
    """Wait until ``n`` workers joined (a worker that cannot start, e.g. a script without the
    ``if __name__ == "__main__":`` guard, is an error after :data:`START_TIMEOUT`, not a hang)."""
    try:
        c.wait_for_workers(n, timeout=START_TIMEOUT)
    except TimeoutError:
        raise RuntimeError(f"{n - joined(c)} of {n} local Dask workers did not start within {START_TIMEOUT:.0f} s "
                           "(their errors are logged above)") from None


def running_local(local: str, workers: int | None):
    """The client of this session's local cluster of that kind and size if it runs with all its
    workers, else None (nothing is started)."""
    n = workers or _default_workers()
    with _CLUSTER_LOCK:
        hit = _CLUSTERS.get((local, n))
    if hit is None or hit.status != "running" or (local == "processes" and joined(hit) < n):
        return None
    return hit


def joined(c) -> int:
    """The workers registered with the client's local scheduler so far (no round trip)."""
    cluster = getattr(c, "_vaplan_cluster", None)
    scheduler = getattr(cluster, "scheduler", None)
    if scheduler is None:  # pragma: no cover - a local cluster always runs its scheduler here
        return len(c.nthreads())
    return len(scheduler.workers)


def cores() -> int:
    """The CPUs this process may use."""
    return _default_workers()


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


@contextmanager
def client(scheduler: str | None = None, local: str = "threads", workers: int | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` (a context manager), its workers warmed (:class:`WarmUp`).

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

        from vaplan.parallel._plugins import WarmUp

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
        check_choice(local, "local scheduler", LOCAL, place="--local")
    yield _local_client(local, workers)


def slots(c) -> int:
    """The worker threads of the client's cluster."""
    return max(1, sum(c.nthreads().values()))


# -- a real cluster on this machine (tests, benchmarks, trying the multi-machine recipe) --------
class LoopbackCluster:
    """``dask scheduler`` and ``dask worker`` subprocesses on 127.0.0.1, exactly as on several
    machines (one thread per worker, no nanny: a killed worker stays dead). Each worker is warmed
    while it starts: ``--preload`` of the modules of this process's warm-ups, then of
    ``vaplan.parallel``. ``grow(n)`` starts workers until ``n`` are alive; :meth:`close` stops them
    all. A context manager."""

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
        from vaplan.parallel._warm import registered

        modules = dict.fromkeys(name.partition(":")[0] for name in registered())
        preload = [arg for m in (*modules, "vaplan.parallel") for arg in ("--preload", m)]
        while sum(p.poll() is None for p in self.workers) < n:
            self.workers.append(self._start(["worker", self.address, "--host", "127.0.0.1", "--nthreads", "1",
                                             "--no-dashboard", "--no-nanny", *preload],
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
