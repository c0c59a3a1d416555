"""Dask sweeps: local threads/processes equal the plain computation; a real dask.distributed scheduler
and two workers on 127.0.0.1 (subprocesses) give the same results; the CLI."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

import vaplan
from support import require_module
from vaplan.analysis import sensitivity, uncertainty
from vaplan.analysis import sweep as S
from vaplan.cli import main
from vaplan.testing import annotated

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"


def _annotated(n=20):
    return annotated(vaplan.load_task(EXAMPLES / "disinfection.yaml"), n=n)


def _same_mc(a, b):
    assert a.samples == b.samples and a.levels == b.levels
    assert np.array_equal(a.level_costs, b.level_costs)
    assert np.array_equal(a.bands, b.bands) and np.array_equal(a.p_level_optimal, b.p_level_optimal)
    assert a.p_plan_optimal == b.p_plan_optimal and a.expected_regret == b.expected_regret
    assert np.array_equal(a.success_bands, b.success_bands) and np.array_equal(a.p_finishes, b.p_finishes)


def test_local_sweeps_equal_plain_calls():
    task = _annotated()
    mc = S.monte_carlo(task, samples=600, chunk=250, seed=5, local="processes", workers=2)
    assert mc.level_costs.shape == (600, len(task.switchable) + 1)
    # each chunk is uncertainty() with its own seed, in order
    ref = np.vstack([uncertainty(task, samples=m, seed=5 + i).level_costs for i, m in enumerate([250, 250, 100])])
    assert np.array_equal(mc.level_costs, ref)
    succ = np.vstack([uncertainty(task, samples=m, seed=5 + i).level_success for i, m in enumerate([250, 250, 100])])
    assert np.array_equal(mc.level_success, succ)
    assert np.array_equal(mc.success_bands, np.quantile(succ, [0.025, 0.5, 0.975], axis=0).T)
    summary = S.monte_carlo(task, samples=600, chunk=250, seed=5, keep_samples=False)
    assert summary.level_success is None and np.array_equal(summary.success_bands, mc.success_bands)
    _same_mc(mc, S.monte_carlo(task, samples=600, chunk=250, seed=5, local="sync"))
    assert abs(mc.p_level_optimal.sum() - 1) < 1e-12 and abs(sum(mc.p_plan_optimal.values()) - 1) < 1e-12
    assert S.sensitivity_sweep(task, chunk=7) == sensitivity(task)
    low = vaplan.load_task(EXAMPLES / "disinfection_low_performer.yaml")
    rows = S.plans_sweep({"avg": task, "low": low}, local="threads")
    for r, t in zip(rows, (task, low), strict=True):
        lv, best = vaplan.levels(t), vaplan.optimum(t)
        assert r.optimal_level == lv.optimal_level and r.optimum_cost == best.expected_cost
        assert r.optimum_plan == best.autonomous and list(r.level_costs) == list(lv.costs)
    path = "nodes.track.autonomous.next[0].p"
    grid = S.grid_sweep(task, {path: [0.1, 0.5], "nodes.track.manual.cost": [10.0, 49.0]})
    assert [tuple(g["values"].values()) for g in grid] == [(0.1, 10.0), (0.1, 49.0), (0.5, 10.0), (0.5, 49.0)]
    for g in grid:
        best = vaplan.optimum(task.with_values(g["values"]))
        assert g["optimum_cost"] == best.expected_cost and tuple(g["optimum_plan"]) == best.autonomous
    bad = S.grid_sweep(task, {path: [1.5]})  # outside (0, 1]: reported per point, not raised
    assert "must be in" in bad[0]["error"]


@pytest.fixture
def cluster(tmp_path):
    """A real ``dask scheduler`` and two ``dask worker`` subprocesses on 127.0.0.1."""
    require_module("distributed")
    from vaplan.parallel import LoopbackCluster

    with LoopbackCluster(2, logdir=tmp_path) as lb:
        assert lb.address.startswith("tcp://127.0.0.1:") and len(lb.client.nthreads()) == 2
        yield lb.address


def test_cluster_results_equal_local_run(cluster, tmp_path, capsys):
    task = _annotated()
    local = S.monte_carlo(task, samples=400, chunk=100, seed=2)
    remote = S.monte_carlo(task, samples=400, chunk=100, seed=2, scheduler=cluster)
    _same_mc(local, remote)
    assert S.sensitivity_sweep(task, chunk=20, scheduler=cluster) == S.sensitivity_sweep(task, chunk=20)
    grid = {"nodes.coverage.autonomous.next[0].p": [0.1, 0.3, 0.6]}
    assert S.grid_sweep(task, grid, scheduler=cluster) == S.grid_sweep(task, grid)
    # the CLI: the same JSON through --scheduler and locally
    f = tmp_path / "t.yaml"
    vaplan.write_task(task, f)
    args = ["sweep", str(f), str(EXAMPLES / "disinfection_low_performer.yaml"), "--json"]
    assert main(args) == 0
    here = json.loads(capsys.readouterr().out)
    assert main(args + ["--scheduler", cluster]) == 0
    there = json.loads(capsys.readouterr().out)
    assert here == there and len(here["plans"]) == 2
    assert main(["uncertainty", str(f), "--samples", "300", "--chunk", "100", "--json", "--scheduler", cluster]) == 0
    u1 = json.loads(capsys.readouterr().out)
    assert main(["uncertainty", str(f), "--samples", "300", "--chunk", "100", "--json", "--local", "sync"]) == 0
    assert u1 == json.loads(capsys.readouterr().out)


def test_sweep_cli_errors(tmp_path, capsys):
    f = str(EXAMPLES / "disinfection.yaml")
    assert main(["sweep", f, "--grid", "nodes.track.manual.cost"]) == 2
    assert "--grid" in capsys.readouterr().err
    assert main(["sweep", f, "--grid", "nodes.nope.cost=1"]) == 2
    err = capsys.readouterr().err
    assert "disinfection.yaml" in err and len(err.strip().splitlines()) == 1
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert main(["sweep", f, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert "scheduler" in capsys.readouterr().err
