"""Sweeps on Dask: per-task / per-operator plans, Monte Carlo and sensitivity grids.

Every sweep is a list of independent jobs, each a pure function of the shared task (shipped once
per worker, :class:`vaplan.parallel.Shared`) and a small per-job part; :mod:`vaplan.parallel` runs
them locally (``local="threads"``, ``"processes"`` or ``"sync"``) or on an existing cluster
(``scheduler="tcp://host:8786"``). Results are combined in job order, and every job is
deterministic (fixed seeds per chunk, chunking independent of the worker count), so a cluster run
equals the local run exactly, whatever the number of workers.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaplan._checks import check_int
from vaplan.errors import InputError, PlanError
from vaplan.model import Task
from vaplan.parallel import LOCAL, imap, run_jobs, task_shared

__all__ = ["run_jobs", "plans_sweep", "operator_plans", "grid_sweep", "monte_carlo", "sensitivity_sweep", "sensitivity_jobs",
           "PlanRow", "LOCAL"]


# -- plans --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanRow:
    """One task's plans: the VAP+ optimal level and its plan/cost, and the exact optimum."""

    name: str
    optimal_level: int
    level_plan: tuple[str, ...]
    level_cost: float
    optimum_plan: tuple[str, ...]
    optimum_cost: float
    level_costs: tuple[float, ...]

    def to_dict(self) -> dict:
        return {"name": self.name, "optimal_level": self.optimal_level, "level_plan": list(self.level_plan),
                "level_cost": self.level_cost, "optimum_plan": list(self.optimum_plan),
                "optimum_cost": self.optimum_cost, "level_costs": list(self.level_costs)}


def _plan_job(job) -> PlanRow:
    from vaplan.planners import levels, optimum

    name, shared = job
    t = shared.value()
    lv = levels(t)
    best = optimum(t)
    L = lv.optimal_level
    return PlanRow(name, L, tuple(lv.levels[L].autonomous), float(lv.levels[L].expected_cost),
                   tuple(best.autonomous), float(best.expected_cost), tuple(float(x) for x in lv.costs))


def plans_sweep(tasks: Mapping[str, Task], **run) -> list[PlanRow]:
    """Plans of many tasks (e.g. one per operator or per task file), one job each."""
    return run_jobs(_plan_job, [(name, task_shared(t)) for name, t in tasks.items()], **run)


def operator_plans(task: Task, store, **run) -> list[PlanRow]:
    """Fit ``task`` per operator from a trial store (:func:`vaplan.data.fit_groups` by operator) and
    plan each operator's task; rows sorted by operator name."""
    from vaplan.analysis._store import operator_fits

    fits = operator_fits(task, store)
    return plans_sweep({name: fr.task for name, fr in fits.items()}, **run)


# -- grids --------------------------------------------------------------------------------------
def _grid_job(task: Task, point: tuple[tuple[str, float], ...]) -> dict:
    from vaplan.planners import levels, optimum

    values = dict(point)
    try:
        t = task.with_values(values)
    except PlanError as exc:
        return {"values": values, "error": str(exc)}
    lv = levels(t)
    best = optimum(t)
    L = lv.optimal_level
    return {"values": values, "optimal_level": L, "level_plan": list(lv.levels[L].autonomous),
            "level_cost": float(lv.levels[L].expected_cost), "optimum_plan": list(best.autonomous),
            "optimum_cost": float(best.expected_cost)}


def grid_sweep(task: Task, grid: Mapping[str, Sequence[float]], **run) -> list[dict]:
    """Plans at every point of the Cartesian grid ``{path: values}`` (row-major in the given order).

    A point the format rejects (e.g. a group's probabilities above 1) gives ``{"values", "error"}``."""
    for path in grid:
        task.get(path)  # raises a PlanError naming a bad path
    keys = list(grid)
    points = [tuple(zip(keys, (float(v) for v in combo), strict=True))
              for combo in itertools.product(*(grid[k] for k in keys))]
    return run_jobs(_grid_job, points, shared=task_shared(task), **run)


# -- Monte Carlo -----------------------------------------------------------------------------------
def _mc_job(task: Task, job: tuple[int, int]) -> dict:
    from vaplan.analysis.uncertainty import uncertainty

    m, seed = job
    res = uncertainty(task, samples=m, seed=seed)
    return {"level_costs": res.level_costs, "level_success": res.level_success, "plans": res.p_plan_optimal,
            "regret": res.expected_regret, "levels": res.levels, "m": m}


def monte_carlo(task: Task, *, samples: int, chunk: int = 2000, seed: int = 0, keep_samples: bool = True,
                **run):
    """:func:`vaplan.analysis.uncertainty` split in chunks of ``chunk`` samples (chunk ``i`` seeded
    ``seed + i``), run as jobs and combined into one :class:`~vaplan.analysis.UncertaintyResult`.

    Chunk results stream back as they finish (:func:`vaplan.parallel.imap`) into one
    (samples, K+1) array of level costs (8 (K+1) bytes per sample, what the exact bands need) and
    are dropped at once; ``keep_samples=False`` (the CLI: only the summary is printed) frees that
    array too and returns an empty ``level_costs``."""
    from vaplan.analysis.uncertainty import UncertaintyResult

    samples = check_int(samples, "samples", low=1, place="--samples")
    chunk = check_int(chunk, "chunk", low=1, place="--chunk")
    sizes = [min(chunk, samples - i) for i in range(0, samples, chunk)]
    starts = np.concatenate([[0], np.cumsum(sizes)])
    C: np.ndarray | None = None
    S: np.ndarray | None = None
    levels: Any = None
    plans: dict[int, Any] = {}  # per chunk: its plan shares, or None (a task that is not decomposable)
    regrets: dict[int, Any] = {}
    for i, part in imap(_mc_job, [(m, seed + i) for i, m in enumerate(sizes)], shared=task_shared(task), **run):
        if C is None or S is None:
            C = np.empty((samples, part["level_costs"].shape[1]))
            S = np.empty_like(C)
            levels = part["levels"]
        C[starts[i]: starts[i + 1]] = part["level_costs"]
        S[starts[i]: starts[i + 1]] = part["level_success"]
        plans[i], regrets[i] = part["plans"], part["regret"]
    if C is None or S is None:  # pragma: no cover - samples >= 1 makes one chunk at least
        raise RuntimeError("no Monte Carlo chunk came back")
    winners = C.shape[1] - 1 - np.argmin(C[:, ::-1], axis=1)
    p_level = np.bincount(winners, minlength=C.shape[1]) / samples
    bands = np.quantile(C, [0.025, 0.5, 0.975], axis=0).T
    p_plan = regret = None
    if all(plans[i] is not None for i in range(len(sizes))):
        counts: dict[tuple[str, ...], float] = {}
        for i, m in enumerate(sizes):  # in chunk order: the same floating-point sums on any cluster
            for k, v in plans[i].items():
                counts[k] = counts.get(k, 0.0) + v * m
        p_plan = {k: v / samples for k, v in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))}
        regret = float(sum(regrets[i] * m for i, m in enumerate(sizes)) / samples)
    finishes = np.isfinite(C).mean(axis=0)
    summary = np.quantile(S, [0.025, 0.5, 0.975], axis=0).T
    kept: np.ndarray | None = S
    if not keep_samples:
        C = np.empty((0, C.shape[1]))
        kept = None
    return UncertaintyResult(samples, levels, bands, p_level, p_plan, regret, C, kept, finishes=finishes,
                             success_summary=summary)


# -- sensitivity ----------------------------------------------------------------------------------
def _sens_job(task: Task, paths: tuple[str, ...]):
    from vaplan.analysis.sensitivity import sensitivity

    return sensitivity(task, paths=list(paths))


def sensitivity_jobs(task: Task, *, chunk: int = 64) -> list[tuple[str, ...]]:
    """The jobs of :func:`sensitivity_sweep`: the task's parameters in their order, ``chunk`` key
    paths a job (one empty job for a task without parameters)."""
    from vaplan.analysis._params import ParamIndex

    paths = ParamIndex(task).order
    return [tuple(paths[i: i + chunk]) for i in range(0, len(paths), chunk)] or [()]


def sensitivity_sweep(task: Task, *, chunk: int = 64, **run):
    """:func:`vaplan.analysis.sensitivity` with the parameters split into jobs of ``chunk`` paths,
    merged in the task's parameter order (the same result as one call)."""
    import dataclasses

    jobs = sensitivity_jobs(task, chunk=chunk)
    parts = run_jobs(_sens_job, jobs, shared=task_shared(task), **run)
    params = tuple(itertools.chain.from_iterable(p.parameters for p in parts))
    return dataclasses.replace(parts[0], parameters=params)


def parse_grid(specs: Iterable[str], *, source: str | None = None) -> dict[str, list[float]]:
    """``PATH=V1,V2,...`` or ``PATH=LO:HI:N`` (N evenly spaced values) -> ``{path: values}``."""
    grid: dict[str, list[float]] = {}
    for spec in specs:
        path, sep, vals = spec.partition("=")
        if not sep or not path or not vals:
            raise InputError(f"expected PATH=V1,V2,... or PATH=LO:HI:N, got {spec!r}", source=source, place="--grid")
        try:
            if ":" in vals:
                lo, hi, n = vals.split(":")
                values = np.linspace(float(lo), float(hi), int(n)).tolist()
            else:
                values = [float(v) for v in vals.split(",")]
        except ValueError:
            raise InputError(f"bad values in {spec!r}", source=source, place="--grid") from None
        if not values or not all(math.isfinite(v) for v in values):
            raise InputError(f"no finite values in {spec!r}", source=source, place="--grid")
        grid[path] = values
    return grid
