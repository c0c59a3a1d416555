"""Simulated disinfection cell benchmarks: real-time factor of the MuJoCo door cell, headless.

Rows:
- ``disinfection.real_time.<plan>``: simulated task seconds (the trials' recorded time: physics
  plus the robot's processing and the operators' decision times) per wall second of whole trials
  through the executive (scene build, physics, the mast camera at 320x240: full RGB-D frames for
  the robot's perception, RGB glances and ray-cast distance readouts for the operators' HUD,
  perception, dose map, outcome detection, failure transitions), one process; median over repeats
  of a few trials each.
  Target >= 5x real time. Plans: all autonomous (camera-heavy), all manual (operators on the HUD).
- baseline: physics only, the cell stepped for the same simulated physics time with the robot
  holding still (ratio = trial wall time / physics-only wall time: the overhead of rendering,
  perception and the modules).
- ``disinfection.real_time.<plan>.one_core``: the same trials in a fresh process pinned to one
  core (``taskset -c 0``, one numba thread): the real-time factor a single worker of the
  experiment gets. Target >= 5x. The note gives the frames analysed and the wall time per frame
  (render, sensor model and the module's analysis); baseline as above, in that process.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import time

from vaplan.runtime import Executive, FailureHandling, FixedPlan, MemoryRecorder
from vaplan.sim.disinfection import skeleton
from vaplan.sim.disinfection.door_experiment import MAX_RETRIES
from vaplan.sim.disinfection.door_modules import DoorModules
from vaplan.sim.disinfection.door_operators import make_disinfection_operators
from vaplan.sim.disinfection.door_world import DoorCell, generate_door_scene

PLANS = {"autonomous": ("P1", "P2", "P3", "P4", "P5", "P6", "P7"), "manual": ()}
#: Failure transitions per trial before an abort: a speed measurement, so long loops are cut short.
BENCH_FAILURES = 5


def _trials(plan, n: int, seed: int) -> tuple[float, float, float]:
    ops = {o.name: o for o in make_disinfection_operators(2, seed=seed)}
    mods = DoorModules(seed=seed, operators=ops)
    ex = Executive(skeleton(), FixedPlan(plan), modules=mods, recorder=MemoryRecorder(),
                   failure=FailureHandling(max_retries=MAX_RETRIES, max_failures=BENCH_FAILURES))
    task_s = 0.0
    t0 = time.perf_counter()
    for k in range(n):
        task_s += ex.run_trial(trial_id=f"b{seed}-{k}", operator_id=f"op{k % 2 + 1}", trial_index=k // 2 + 1).cost
    mods.close()  # finishes the last trial: its frames count
    _FRAMES[0] += mods.frames
    ex.close()
    return task_s, mods.sim_seconds, time.perf_counter() - t0


def _physics_only(sim_seconds: float, seed: int) -> float:
    cell = DoorCell(generate_door_scene(seed=seed))
    t0 = time.perf_counter()
    cell.advance(max(1, int(sim_seconds / 0.05)))
    wall = time.perf_counter() - t0
    cell.close()
    return wall


def _child(plan: str, repeats: int, trials: int) -> None:
    """One process's measurement (the one-core rows): JSON on stdout."""
    _trials(PLANS["autonomous"], 1, 99)  # warm-up: numba, renderer
    out = []
    for r in range(repeats):
        frames0 = _frames()
        task_s, sim, wall = _trials(PLANS[plan], trials, seed=r)
        out.append({"task_s": task_s, "sim": sim, "wall": wall, "physics": _physics_only(sim, seed=r),
                    "frames": _frames() - frames0})
    print(json.dumps(out))


_FRAMES = [0]


def _frames() -> int:
    return _FRAMES[0]


def _one_core(plan: str, repeats: int, trials: int) -> dict | None:
    taskset = shutil.which("taskset")
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    env.setdefault("MUJOCO_GL", "egl")
    code = f"from benchmarks.bench_disinfection import _child; _child({plan!r}, {repeats}, {trials})"
    cmd = [sys.executable, "-c", code]
    if taskset:
        cmd = [taskset, "-c", "0", *cmd]
    try:
        done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=3600, check=True)
    except (subprocess.SubprocessError, OSError):
        return None
    got = json.loads(done.stdout.strip().splitlines()[-1])
    f = statistics.median(g["task_s"] / g["wall"] for g in got)
    w = statistics.median(g["wall"] for g in got)
    b = statistics.median(g["physics"] for g in got)
    frames = sum(g["frames"] for g in got)
    per_frame = sum(g["wall"] for g in got) / frames if frames else float("nan")
    return {
        "benchmark": f"disinfection.real_time.{plan}.one_core",
        "median_s": w / trials,
        "target": ">= 5x real time on one core (task s / wall s)",
        "baseline": "physics only, same simulated physics time, same process",
        "ratio": w / b if b > 0 else None,
        "note": f"{f:.1f}x real time on one core (taskset -c 0{'' if taskset else ' unavailable'}, 1 numba thread); "
                f"{frames} frames, {1000 * per_frame:.0f} ms wall per frame all in; "
                f"{'meets' if f >= 5 else 'MISSES'} target",
    }


def run(repeats: int = 3, trials: int = 2) -> list[dict]:
    rows = []
    _trials(PLANS["autonomous"], 1, 99)  # warm-up: numba, renderer
    for name, plan in PLANS.items():
        factors, walls, physics, base = [], [], [], []
        for r in range(repeats):
            task_s, sim, wall = _trials(plan, trials, seed=r)
            factors.append(task_s / wall)
            walls.append(wall)
            physics.append(sim / wall)
            base.append(_physics_only(sim, seed=r))
        f = statistics.median(factors)
        w = statistics.median(walls)
        b = statistics.median(base)
        rows.append({
            "benchmark": f"disinfection.real_time.{name}",
            "median_s": w / trials,
            "target": ">= 5x real time (task s / wall s)",
            "baseline": "physics only, same simulated physics time",
            "ratio": w / b if b > 0 else None,
            "note": f"{f:.1f}x real time (physics alone {statistics.median(physics):.1f}x); "
                    f"median_s = wall s per trial; {'meets' if f >= 5 else 'MISSES'} target",
        })
    for name in PLANS:
        row = _one_core(name, repeats, trials)
        if row is not None:
            rows.append(row)
    return rows


if __name__ == "__main__":  # pragma: no cover
    for row in run():
        print(row)
