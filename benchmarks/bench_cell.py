"""Simulated picking cell benchmarks: real-time factor of the MuJoCo cell, headless.

Rows:
- ``cell.real_time.<plan>.<condition>``: simulated seconds per wall second of whole trials through
  the executive (scene build, physics, camera rendering at 320x240, perception, outcome detection),
  one process; median over repeats of a few trials each. Target >= 5x real time. Plans: all
  autonomous (camera-heavy), all manual (simulated operators, physics-heavy).
- baseline: the same trials with the camera frame rendered but perception skipped is not meaningful
  for a user, so the baseline is physics only: the cell stepped for the same simulated time with
  the arm holding still (ratio = trial wall time / physics-only wall time: the overhead of
  rendering, perception and the modules).
"""

from __future__ import annotations

import statistics
import time

from vaplan.runtime import Executive, FixedPlan, MemoryRecorder
from vaplan.sim.picking import make_cell_operators, skeleton
from vaplan.sim.picking.pick_modules import CellModules
from vaplan.sim.picking.pick_world import CONTROL_DT, Cell, generate_cell_scene

PLANS = {"autonomous": ("P1", "P2", "P3", "P4", "P5"), "manual": ()}


def _trials(condition: str, plan, n: int, seed: int) -> tuple[float, float]:
    ops = {o.name: o for o in make_cell_operators(2, seed=seed)}
    mods = CellModules(condition, seed=seed, operators=ops)
    ex = Executive(skeleton(), FixedPlan(plan), modules=mods, recorder=MemoryRecorder())
    t0 = time.perf_counter()
    for k in range(n):
        ex.run_trial(trial_id=f"b{seed}-{k}", operator_id=f"op{k % 2 + 1}", trial_index=k // 2 + 1)
    mods.close()
    return mods.sim_seconds, time.perf_counter() - t0


def _physics_only(condition: str, sim_seconds: float, seed: int) -> float:
    t0 = time.perf_counter()
    cell = Cell(generate_cell_scene(condition, seed=seed))
    cell.advance(int(sim_seconds / CONTROL_DT))
    return time.perf_counter() - t0


def run(repeats: int = 3, trials: int = 4) -> list[dict]:
    rows = []
    _trials("uncluttered", PLANS["autonomous"], 1, 99)  # warm-up: numba, recogniser, renderer
    for condition in ("uncluttered", "cluttered"):
        for name, plan in PLANS.items():
            factors, walls, sims, base = [], [], [], []
            for r in range(repeats):
                sim, wall = _trials(condition, plan, trials, seed=r)
                factors.append(sim / wall)
                walls.append(wall)
                sims.append(sim)
                base.append(_physics_only(condition, sim, seed=r))
            f = statistics.median(factors)
            w = statistics.median(walls)
            b = statistics.median(base)
            rows.append({
                "benchmark": f"cell.real_time.{name}.{condition}",
                "median_s": w / trials,
                "target": ">= 5x real time (sim s / wall s)",
                "baseline": "physics only, same simulated time",
                "ratio": w / b if b > 0 else None,
                "note": f"{f:.1f}x real time; {statistics.median(sims) / trials:.1f} sim s per trial; "
                        f"median_s = wall s per trial; {'meets' if f >= 5 else 'MISSES'} target",
            })
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
