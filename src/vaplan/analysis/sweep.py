"""Sweeps on Dask: per-task / per-operator plans, Monte Carlo and sensitivity grids.

Every sweep is a list of independent jobs, each a pure function of plain data (tasks travel as
their ``vaplan/1`` text, since :class:`~vaplan.model.Task` holds read-only mappings that do not
pickle). :func:`run_jobs` runs them

- locally (the default): ``dask.compute`` with the ``"threads"`` or ``"processes"`` scheduler
  (``local="sync"`` runs them in this thread, for debugging); or
- on an existing cluster: ``scheduler="tcp://host:8786"`` connects a ``distributed.Client``,
  maps the jobs, gathers the results in order and disconnects (the cluster keeps running).

Results are combined in job order, and every job is deterministic (fixed seeds per chunk), so a
cluster run equals the local run exactly.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaplan.errors import InputError, PlanError, require
from vaplan.model import Task, dump_task, loads_task

__all__ = ["run_jobs", "plans_sweep", "operator_plans", "grid_sweep", "monte_carlo", "sensitivity_sweep",
           "PlanRow", "LOCAL"]

LOCAL = ("threads", "processes", "sync")


@functools.lru_cache(maxsize=64)
def _task(text: str) -> Task:
    return loads_task(text, source="<sweep>")


def _text(task: Task) -> str:
    return dump_task(task, fmt="yaml")


def run_jobs(func: Callable[[Any], Any], jobs: Sequence[Any], *, scheduler: str | None = None,
             local: str = "threads", workers: int | None = None, progress: Callable[[int], None] | None = None
             ) -> list:
    """``[func(job) for job in jobs]`` on Dask (module docstring); ``progress(done)`` after each job
    finishes when given. ``func`` must be importable (module level) for processes and clusters."""
    jobs = list(jobs)
    if not jobs:
        return []
    if scheduler:
        distributed = require("distributed", "dask")
        try:
            import dask

            timeout = dask.config.get("distributed.comm.timeouts.connect", "30s")
            client = distributed.Client(scheduler, timeout=timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot reach the Dask scheduler: {exc}", place="--scheduler") from None
        try:
            futures = client.map(func, jobs, pure=False)
            if progress is None:
                return client.gather(futures)
            out = []
            for f in futures:
                out.append(f.result())
                progress(len(out))
            return out
        finally:
            client.close()
    if local not in LOCAL:
        raise InputError(f"local scheduler must be one of {', '.join(LOCAL)}, got {local!r}", place="--local")
    dask = require("dask", "dask")
    if local == "sync" or len(jobs) == 1:
        out = []
        for i, j in enumerate(jobs):
            out.append(func(j))
            if progress is not None:
                progress(i + 1)
        return out
    kw = {"num_workers": workers} if workers else {}
    if progress is None:
        return list(dask.compute(*[dask.delayed(func, pure=False)(j) for j in jobs], scheduler=local, **kw))
    # progress: compute in waves of a few jobs per worker
    n = workers or 4
    out = []
    for i in range(0, len(jobs), 2 * n):
        wave = jobs[i: i + 2 * n]
        out.extend(dask.compute(*[dask.delayed(func, pure=False)(j) for j in wave], scheduler=local, **kw))
        progress(len(out))
    return out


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


def _plan_job(job: tuple[str, str]) -> PlanRow:
    from vaplan.planners import levels, optimum

    name, text = job
    t = _task(text)
    lv = levels(t)
    best = optimum(t)
    L = lv.optimal_level
    return PlanRow(name, L, tuple(lv.levels[L].autonomous), float(lv.levels[L].expected_cost),
                   tuple(best.autonomous), float(best.expected_cost), tuple(float(x) for x in lv.costs))


def plans_sweep(tasks: Mapping[str, Task], **run) -> list[PlanRow]:
    """Plans of many tasks (e.g. one per operator or per task file), one job each."""
    return run_jobs(_plan_job, [(name, _text(t)) for name, t in tasks.items()], **run)


def operator_plans(task: Task, store, **run) -> list[PlanRow]:
    """Fit ``task`` per operator from a trial store (:func:`vaplan.data.fit_groups` by operator) and
    plan each operator's task; rows sorted by operator name."""
    from vaplan.analysis._store import operator_fits

    fits = operator_fits(task, store)
    return plans_sweep({name: fr.task for name, fr in fits.items()}, **run)


# -- grids --------------------------------------------------------------------------------------
def _grid_job(job: tuple[str, tuple[tuple[str, float], ...]]) -> dict:
    from vaplan.planners import levels, optimum

    text, point = job
    values = dict(point)
    try:
        t = _task(text).with_values(values)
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
    text = _text(task)
    keys = list(grid)
    points = [tuple(zip(keys, (float(v) for v in combo), strict=True))
              for combo in itertools.product(*(grid[k] for k in keys))]
    return run_jobs(_grid_job, [(text, p) for p in points], **run)


# -- Monte Carlo -----------------------------------------------------------------------------------
def _mc_job(job: tuple[str, int, int]) -> dict:
    from vaplan.analysis.uncertainty import uncertainty

    text, m, seed = job
    res = uncertainty(_task(text), samples=m, seed=seed)
    return {"level_costs": res.level_costs, "plans": res.p_plan_optimal, "regret": res.expected_regret,
            "levels": res.levels, "m": m}


def monte_carlo(task: Task, *, samples: int, chunk: int = 2000, seed: int = 0, **run):
    """:func:`vaplan.analysis.uncertainty` split in chunks of ``chunk`` samples (chunk ``i`` seeded
    ``seed + i``), run as jobs and combined into one :class:`~vaplan.analysis.UncertaintyResult`."""
    from vaplan.analysis.uncertainty import UncertaintyResult

    if samples < 1 or chunk < 1:
        raise InputError("samples and chunk must be >= 1", place="--samples")
    text = _text(task)
    sizes = [min(chunk, samples - i) for i in range(0, samples, chunk)]
    parts = run_jobs(_mc_job, [(text, m, seed + i) for i, m in enumerate(sizes)], **run)
    C = np.vstack([p["level_costs"] for p in parts])
    winners = C.shape[1] - 1 - np.argmin(C[:, ::-1], axis=1)
    p_level = np.bincount(winners, minlength=C.shape[1]) / samples
    bands = np.quantile(C, [0.025, 0.5, 0.975], axis=0).T
    p_plan = regret = None
    if all(p["plans"] is not None for p in parts):
        counts: dict[tuple[str, ...], float] = {}
        for p in parts:
            for k, v in p["plans"].items():
                counts[k] = counts.get(k, 0.0) + v * p["m"]
        p_plan = {k: v / samples for k, v in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))}
        regret = float(sum(p["regret"] * p["m"] for p in parts) / samples)
    return UncertaintyResult(samples, parts[0]["levels"], bands, p_level, p_plan, regret, C)


# -- sensitivity ----------------------------------------------------------------------------------
def _sens_job(job: tuple[str, tuple[str, ...]]):
    from vaplan.analysis.sensitivity import sensitivity

    text, paths = job
    return sensitivity(_task(text), paths=list(paths))


def sensitivity_sweep(task: Task, *, chunk: int = 64, **run):
    """:func:`vaplan.analysis.sensitivity` with the parameters split into jobs of ``chunk`` paths,
    merged in the task's parameter order (the same result as one call)."""
    import dataclasses

    from vaplan.analysis._params import ParamIndex

    paths = ParamIndex(task).order
    text = _text(task)
    jobs = [(text, tuple(paths[i: i + chunk])) for i in range(0, len(paths), chunk)] or [(text, ())]
    parts = run_jobs(_sens_job, jobs, **run)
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
