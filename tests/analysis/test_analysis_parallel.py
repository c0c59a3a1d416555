"""Scale-out (vaplan.parallel): seeded results equal across 1, 2 and 4 workers (local, and a real
``dask scheduler`` + ``dask worker`` processes on 127.0.0.1), the task sent once per worker, and a
worker killed mid-sweep rescheduled by Dask without losing or duplicating a result."""

from __future__ import annotations

import json
import os
import pathlib
import signal

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vaplan
from support import require_module
from vaplan import parallel as P
from vaplan.analysis import sweep as S
from vaplan.analysis import uncertainty
from vaplan.analysis.synth import annotated
from vaplan.sim import PolicySpec, simulate

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


def _annotated(name="disinfection.yaml", n=20):
    return annotated(vaplan.load_task(EXAMPLES / name), n=n)


def _reference(task, samples, chunk, seed):
    """The plain computation: one uncertainty() per chunk, chunk i seeded seed + i, in order."""
    sizes = [min(chunk, samples - i) for i in range(0, samples, chunk)]
    return np.vstack([uncertainty(task, samples=m, seed=seed + i).level_costs for i, m in enumerate(sizes)])


def _same(a, b):
    assert a.samples == b.samples and a.levels == b.levels
    assert np.array_equal(a.level_costs, b.level_costs) and np.array_equal(a.bands, b.bands)
    assert np.array_equal(a.p_level_optimal, b.p_level_optimal)
    assert a.p_plan_optimal == b.p_plan_optimal and a.expected_regret == b.expected_regret


def _need_distributed():
    require_module("distributed", hint="pip install 'vaplan[dask]'")


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(samples=st.integers(1, 300), chunk=st.integers(1, 120), seed=st.integers(0, 10_000))
def test_threads_equal_the_plain_computation(samples, chunk, seed):
    _need_distributed()
    task = _annotated()
    mc = S.monte_carlo(task, samples=samples, chunk=chunk, seed=seed, local="threads", workers=3)
    assert np.array_equal(mc.level_costs, _reference(task, samples, chunk, seed))
    _same(mc, S.monte_carlo(task, samples=samples, chunk=chunk, seed=seed, local="sync"))


def test_local_results_equal_across_1_2_4_workers():
    _need_distributed()
    task = _annotated()
    ref = S.monte_carlo(task, samples=900, chunk=100, seed=3, local="sync")
    assert np.array_equal(ref.level_costs, _reference(task, 900, 100, 3))
    for local, n in (("threads", 1), ("processes", 2), ("threads", 4)):
        _same(ref, S.monte_carlo(task, samples=900, chunk=100, seed=3, local=local, workers=n))
    summary = S.monte_carlo(task, samples=900, chunk=100, seed=3, local="threads", workers=2, keep_samples=False)
    assert summary.level_costs.shape[0] == 0 and summary.to_dict() == ref.to_dict()
    sens = S.sensitivity_sweep(task, chunk=9, local="sync")
    assert S.sensitivity_sweep(task, chunk=9, local="processes", workers=2) == sens
    assert S.sensitivity_sweep(task, chunk=9, local="threads", workers=4) == sens
    sims = [simulate(task, PolicySpec("optimal"), trials=900, seed=4, workers=w, chunk=100).costs for w in (1, 2)]
    assert sims[0] == sims[1] and len(sims[0]) == 900


def test_task_sent_once_per_local_worker():
    _need_distributed()
    task = _annotated("disinfection_low_performer.yaml")
    key = P.task_shared(task).key
    S.monte_carlo(task, samples=1200, chunk=50, seed=1, local="processes", workers=2)  # 24 chunks
    with P.client(local="processes", workers=2) as c:
        got = c.run(P.received)
    assert len(got) == 2 and all(r.get(key) == 1 for r in got.values()), got


def test_local_workers_and_this_process_keep_glibcs_dynamic_malloc():
    """Dask's nanny would start workers with MALLOC_TRIM_THRESHOLD_ (and leave it in this process's
    environment): vaplan's local clusters do not."""
    _need_distributed()
    with P.client(local="processes", workers=2) as c:
        got = c.run(lambda: __import__("os").environ.get("MALLOC_TRIM_THRESHOLD_"))
    assert list(got.values()) == [None, None]
    assert "MALLOC_TRIM_THRESHOLD_" not in os.environ


_FAULTS = """
import json, resource, numpy as np
from vaplan import parallel
def faults():
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(50):
        a = np.ones(1 << 18)  # 2 MB, freed again (under numpy's 4 MB huge-page threshold)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
before = faults()
restored = parallel.restore_malloc()
faults()
print(json.dumps([before, restored, faults()]))
"""


@pytest.mark.parametrize("env", ["65536", None])
def test_restore_malloc_undoes_dasks_trim_threshold(env):
    """With Dask's MALLOC_TRIM_THRESHOLD_ every 2 MB array faults its pages in again; after
    restore_malloc (which warm_up calls on every worker) a reused one does not. (Arrays of 4 MB and
    more get huge pages when the mapping happens to be aligned, which depends on what else the
    process has mapped, so they would make the count a matter of luck.)"""
    import subprocess
    import sys

    environ = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    if env is not None:
        environ["MALLOC_TRIM_THRESHOLD_"] = env
    out = subprocess.run([sys.executable, "-c", _FAULTS], env=environ, capture_output=True, text=True, timeout=120)
    before, restored, after = json.loads(out.stdout)
    assert restored is (env is not None)
    if env is not None:
        assert before > 10_000  # 50 x 512 pages
    assert after < 100


# -- a real loopback cluster ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def loopback(tmp_path_factory):
    """``dask scheduler`` + ``dask worker`` subprocesses on 127.0.0.1 (workers added per test)."""
    _need_distributed()
    with P.LoopbackCluster(logdir=tmp_path_factory.mktemp("dask")) as lb:
        yield lb


def test_cluster_workers_are_warm_before_any_client(tmp_path):
    """``dask worker --preload vaplan.parallel`` warms the kernels while the worker starts."""
    _need_distributed()
    with P.LoopbackCluster(1, logdir=tmp_path) as lb:
        # a lambda travels by value (this test module is not importable on the worker)
        warm = lb.client.run(lambda: __import__("vaplan.parallel", fromlist=["_WARM"])._WARM)
        assert list(warm.values()) == [True]


def _threads_of_job(job):
    import numba

    return numba.get_num_threads()


def test_sync_runs_each_job_on_one_core_and_restores_the_callers_threads():
    import numba

    before = numba.get_num_threads()
    assert P.run_jobs(_threads_of_job, [0, 1, 2], local="sync") == [P.COMPUTE_THREADS] * 3
    assert numba.get_num_threads() == before
    # a lone job of the other modes runs in-process on numba's threads as set by the caller
    assert P.run_jobs(_threads_of_job, [0], local="threads") == [before]


def test_cluster_results_equal_across_1_2_4_workers(loopback):
    task = _annotated()
    ref = S.monte_carlo(task, samples=800, chunk=100, seed=7, local="sync")
    grid = {"nodes.coverage.autonomous.next[0].p": [0.1, 0.3, 0.6]}
    grid_ref = S.grid_sweep(task, grid, local="sync")
    sim_ref = simulate(task, PolicySpec("level", 2), trials=600, seed=8, workers=1, chunk=100)
    for n in (1, 2, 4):
        loopback.grow(n)
        assert len(loopback.client.nthreads()) == n
        _same(ref, S.monte_carlo(task, samples=800, chunk=100, seed=7, scheduler=loopback.address))
        assert S.grid_sweep(task, grid, scheduler=loopback.address) == grid_ref
        sim = simulate(task, PolicySpec("level", 2), trials=600, seed=8, chunk=100, scheduler=loopback.address)
        assert sim.costs == sim_ref.costs and sim.n_events == sim_ref.n_events


def test_task_sent_once_per_cluster_worker(loopback):
    loopback.grow(2)
    task = _annotated("disinfection_low_performer.yaml", n=30)
    key = P.task_shared(task).key
    before = loopback.client.run(P.received)
    S.monte_carlo(task, samples=2000, chunk=50, seed=1, scheduler=loopback.address)  # 40 chunks
    after = loopback.client.run(P.received)
    sent = {w: after[w].get(key, 0) - before.get(w, {}).get(key, 0) for w in after}
    assert len(sent) >= 2 and all(v == 1 for v in sent.values()), sent


def test_worker_killed_mid_sweep_is_rescheduled(loopback):
    loopback.grow(2)
    task = _annotated(n=40)
    jobs = [(50, 11 + i) for i in range(40)]
    ref = dict(P.imap(S._mc_job, jobs, shared=P.task_shared(task), local="sync"))
    victim = max(loopback.pids().values())
    killed = []

    def kill(done: int) -> None:
        if done == 3:
            os.kill(victim, signal.SIGKILL)
            killed.append(done)

    seen = []
    for i, res in P.imap(S._mc_job, jobs, shared=P.task_shared(task), scheduler=loopback.address, progress=kill):
        seen.append(i)
        assert np.array_equal(res["level_costs"], ref[i]["level_costs"]) and res["regret"] == ref[i]["regret"]
    assert killed == [3]
    assert sorted(seen) == list(range(len(jobs)))  # every chunk once: none lost, none twice
    assert victim not in loopback.pids().values()


def test_cli_simulate_and_uncertainty_on_the_cluster(loopback, tmp_path, capsys):
    from vaplan.cli import main

    loopback.grow(2)
    f = str(EXAMPLES / "disinfection.yaml")
    args = ["simulate", f, "--level", "1", "--trials", "1200", "--seed", "3", "--json", "--no-progress"]
    assert main(args + ["--store", str(tmp_path / "a.db"), "--workers", "1"]) == 0
    here = json.loads(capsys.readouterr().out)
    assert main(args + ["--store", str(tmp_path / "b.db"), "--scheduler", loopback.address]) == 0
    there = json.loads(capsys.readouterr().out)
    for k in ("trials", "successes", "n_events", "measured", "stderr"):
        assert here[k] == there[k], k
    assert main(["uncertainty", f, "--samples", "50", "--chunk", "0", "--local", "sync"]) == 2
    assert "--chunk" in capsys.readouterr().err
