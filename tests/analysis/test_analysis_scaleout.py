"""Local process workers that start only when they pay off, and work-sharing while they start:
the decision rule's properties, the same summaries with and without workers, every job once and
the first ones in this process, a real LocalCluster started in the background (its workers get
the lean settings and die with this process), the CLI's ``--local processes``."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vaplan
from support import require, require_module, wait_until
from vaplan import parallel as P
from vaplan.analysis import sweep as S
from vaplan.cli import main
from vaplan.errors import InputError
from vaplan.parallel import _cluster
from vaplan.testing import annotated

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"

times = st.floats(1e-4, 10.0)


def _rule(remaining, wall, cpu, **kw):
    return P.pays_off(remaining, wall, cpu, **{"workers": 2, "cores": 2, **kw})


@settings(max_examples=200, deadline=None)
@given(remaining=st.integers(0, 10_000), wall=times, cpu=times, setup=st.floats(0, 5), share=st.floats(0.05, 1),
       start=st.floats(0, 5), more=st.integers(1, 10_000))
def test_pays_off_grows_with_the_work_left_and_shrinks_with_the_costs(remaining, wall, cpu, setup, share, start,
                                                                      more):
    kw = {"setup": setup, "share": share, "start_cpu": start}
    if _rule(remaining, wall, cpu, **kw):
        assert remaining > 0
        assert _rule(remaining + more, wall, cpu, **kw)  # more jobs left: still worth it
        assert _rule(remaining, wall, cpu, **{**kw, "start_cpu": start / 2})  # cheaper start-ups too
        assert _rule(remaining, wall, cpu, **{**kw, "share": min(1.0, share * 1.5)})  # a quieter machine too
    assert not _rule(0, wall, cpu, **kw)


@given(remaining=st.integers(1, 10**6), wall=times, share=st.floats(0.05, 1))
def test_never_pays_off_against_an_in_process_run_on_every_core(remaining, wall, share):
    """Two workers on two cores cannot beat jobs that already keep both cores busy here."""
    assert not _rule(remaining, wall, 2 * wall, share=share, start_cpu=0.0)
    assert not P.pays_off(remaining, wall, 4 * wall, workers=8, cores=4, start_cpu=0.0)


def test_pays_off_for_one_threaded_jobs_once_the_start_up_is_earned():
    # a job on one thread here (cpu == wall): two workers halve the time, after 2 x 1 s of start-up
    # on 2 cores (1 s) and one job of tail
    assert not _rule(10, 0.1, 0.1, start_cpu=1.0)
    assert _rule(10_000, 0.1, 0.1, start_cpu=1.0)
    n = next(r for r in range(1, 1000) if _rule(r, 0.1, 0.1, start_cpu=1.0))
    assert 20 < n < 40  # 1 s + 0.105 s + r * 0.0525 s < r * 0.1 s from r = 24 on
    # the same times measured while this process's threads ran half the time they could: the
    # workers would get half a core each
    assert not _rule(n, 0.1, 0.1, start_cpu=1.0, share=0.5)


def _need_distributed():
    require_module("distributed", hint="pip install 'vaplan[dask]'")


def _processes_cluster(n=2):
    with _cluster._CLUSTER_LOCK:
        return _cluster._CLUSTERS.get(("processes", n))


def test_auto_runs_here_when_workers_cannot_pay_off():
    _need_distributed()
    P.shutdown()
    task = annotated(vaplan.load_task(EXAMPLES / "disinfection.yaml"), n=20)
    ref = S.monte_carlo(task, samples=300, chunk=50, seed=2, local=None)  # in this process, no Dask
    done = []
    got = S.monte_carlo(task, samples=300, chunk=50, seed=2, local="processes", workers=2, start="auto",
                        progress=done.append)
    assert got.to_dict() == ref.to_dict() and np.array_equal(got.level_costs, ref.level_costs)
    assert done == list(range(1, 7))
    assert _processes_cluster() is None  # six jobs of a few ms: no worker was started


def test_start_must_be_known():
    with pytest.raises(InputError, match="start must be one of"):
        P.run_jobs(abs, [1, 2], local="processes", start="later")


def _here_until_a_worker_joined(job):
    """This process (``job[1]``) waits in its first job until a worker joined (so the workers get
    jobs, whatever the machine's load); a worker answers at once. The job and where it ran."""
    import os
    import time

    i, parent = job
    if os.getpid() == parent:
        from vaplan.parallel import _cluster

        t0 = time.monotonic()
        while time.monotonic() - t0 < 240:
            with _cluster._CLUSTER_LOCK:
                c = _cluster._CLUSTERS.get(("processes", 2))
            if c is not None and _cluster.joined(c) >= 1:
                break
            time.sleep(0.05)
    return i, os.getpid()


@pytest.mark.timeout(300)
def test_work_sharing_on_a_real_local_cluster():
    """``start="share"``: jobs run here while the workers start and on the workers once they join;
    every job once, job 0 here, the results in job order; the workers got the lean settings."""
    _need_distributed()
    P.shutdown()
    me = os.getpid()
    jobs = [(i, me) for i in range(40)]
    seen = []
    for i, res in P.imap(_here_until_a_worker_joined, jobs, local="processes", workers=2, start="share"):
        seen.append(i)
        assert res[0] == i
        if i == 0:
            assert res[1] == me
    assert sorted(seen) == list(range(40))
    out = P.run_jobs(_here_until_a_worker_joined, jobs, local="processes", workers=2, start="share")
    assert [r[0] for r in out] == list(range(40))
    c = _processes_cluster()
    assert c is not None and _cluster.joined(c) >= 1
    pids = {r[1] for r in out}
    assert pids - {me}, "no job ran on a worker"  # the workers had jobs as soon as one joined
    settings = c.run(lambda: (__import__("dask").config.get("distributed.admin.tick.interval"),
                              __import__("os").environ.get("MALLOC_TRIM_THRESHOLD_")))
    assert all(v == ("100ms", None) for v in settings.values()), settings
    assert "MALLOC_TRIM_THRESHOLD_" not in os.environ
    P.shutdown()


def test_summaries_identical_with_and_without_workers(tmp_path):
    """A Monte Carlo sweep gives the same summary in this process (numba's threads), on one core,
    and shared with workers (started at once; they compute with one thread each)."""
    _need_distributed()
    P.shutdown()
    task = annotated(vaplan.load_task(EXAMPLES / "disinfection_low_performer.yaml"), n=20)
    run = {"samples": 480, "chunk": 40, "seed": 7, "keep_samples": False}
    ref = S.monte_carlo(task, local=None, **run).to_dict()
    assert S.monte_carlo(task, local="sync", **run).to_dict() == ref
    assert S.monte_carlo(task, local="processes", workers=2, start="share", **run).to_dict() == ref
    assert S.monte_carlo(task, local="processes", workers=2, start="auto", **run).to_dict() == ref  # started: used
    P.shutdown()


def test_cli_local_processes_gives_the_in_process_summary(tmp_path, capsys):
    path = tmp_path / "t.yaml"
    vaplan.write_task(annotated(vaplan.load_task(EXAMPLES / "disinfection.yaml"), n=20), path)
    args = ["sweep", str(path), "--samples", "400", "--chunk", "100", "--seed", "3", "--json"]
    assert main(args) == 0
    ref = json.loads(capsys.readouterr().out)
    assert main([*args, "--local", "processes", "--workers", "2"]) == 0
    assert json.loads(capsys.readouterr().out) == ref


_KILLED = """
import os, sys, time
from vaplan import parallel

def job(x):
    time.sleep(0.5)
    return os.getpid()

if __name__ == "__main__":
    for i, pid in parallel.imap(job, list(range(100_000)), local="processes", workers=2, start="share"):
        if pid != os.getpid():
            print(pid, flush=True)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[-1][0] != "Z"
    except OSError:
        return False


@pytest.mark.timeout(240)
def test_workers_started_in_the_background_exit_when_the_client_is_killed(tmp_path):
    require(os.path.exists("/proc/self/task"), "Linux /proc")
    _need_distributed()
    script = tmp_path / "killed.py"
    script.write_text(_KILLED)
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                         text=True)
    workers: set[int] = set()
    try:
        assert p.stdout is not None
        while len(workers) < 2:  # the pids of workers that returned a job
            line = p.stdout.readline()
            assert line, "the client ended before two workers computed"
            workers.add(int(line))
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
        wait_until(lambda: not any(_alive(w) for w in workers), timeout=20, interval=0.1,
                   what="the orphaned workers to exit")
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
        if p.stdout is not None:
            p.stdout.close()
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
