"""The thesis' Ch. 6 experiment (and the Ch. 2 VAP experiment) end to end in the simulated cell.

:func:`run_experiment` for one condition:

1. **data**: each of ``M`` simulated operators does ``N`` rounds of an autonomous-only trial, a
   manual-only trial and an "operator selects" trial (P3 manual, P1 autonomous, the rest manual:
   the only way a manual P3 is reached, since P3 precedes only an autonomous P1, section 6.1), each
   round in both P2/P4 orders at the same trial index (so every node is fitted over the operators'
   whole learning curve, as the levels run it), all through the real executive into the trial
   store (``DIR/trials.db``);
2. **fit** (:func:`vaplan.data.fit`, local attribution), then per subtask and mode the nodes that
   label the same module (P2/P4 before or after each other) are pooled, n-weighted (Tables 6.1/6.2
   give one number per module);
3. **plan**: the VAP+ ladder (Alg. 3.1) and the optimum of the fitted task;
4. **validate**: every level's plan run ``N`` times by each operator;

Every trial of steps 1 and 4 runs until it *finishes* (section 6.2's hard fault: the arm goes back to
the imaging pose, then the pick starts again): a fault continues at the skeleton's ``home`` node,
whose execution is the simulated return to the imaging pose and is timed like any module, so the
measured cost of a trial is its time to finish and nothing assumed is charged to it; the fit
prices ``home`` from those times. After the return the workspace is laid out again (a new layout of
the condition, as an experimenter resets the items after a hard fault), so restarted picks are
independent attempts, the assumption of the geometric restart the model makes. A trial that reaches :data:`MAX_RESTARTS` failures ends as an
abort (counted in the summary's ``capped``).
5. **compare** (:func:`vaplan.data.compare`): predicted vs measured per level, Tables 6.3/6.4;
6. **Ch. 2**: the chain form of the task under VAP (Alg. 2.1) with fixed A_L (Tables 2.1, 2.2)
   against operators choosing A_L between trials by the observed rule (Table 2.3; see
   :class:`LoseShiftOperator`).

Writes ``DIR/summary.json``, ``DIR/report.html`` (curves as inline SVG), ``DIR/fitted.yaml``.
Trials run in worker processes (fork; each builds its own MuJoCo renderer), the results written
by the parent.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from vaplan._checks import check_int
from vaplan.errors import InputError

__all__ = ["run_experiment", "ExperimentResult", "pool_by_subtask", "LoseShiftOperator", "FAILURE_COST",
           "MAX_RESTARTS", "return_to_imaging_pose"]

#: The Ch. 2 chain's flat failure cost (its trials end at a fault; Tables 2.1-2.3 count them).
FAILURE_COST = 10.0
#: Failure transitions (restarts) allowed per trial before it ends as an abort (``--max-restarts``).
MAX_RESTARTS = 10
#: The arm's speeds while returning to the imaging pose (m/s, rad/s).
HOME_SPEED, HOME_ROLL_SPEED = 0.2, 1.0
#: An operator re-attempts a subtask at most this often; the next re-attempt is a hard fault.
MAX_RETRIES = 3
_AUTO_ALL = ("P1", "P2", "P3", "P4", "P5")


# ---------------------------------------------------------------------------------------------
# workers
# ---------------------------------------------------------------------------------------------


def _policy(spec):
    from vaplan.runtime import FixedPlan, VapPlus, VapThreshold

    kind, value = spec
    if kind == "plan":
        return FixedPlan(tuple(value))
    if kind == "level":
        return VapPlus(int(value))
    if kind == "vap":
        return VapThreshold(int(value))
    raise InputError(f"unknown policy spec {spec!r}")


class LoseShiftOperator:
    """The Ch. 2 operators' A_L rule as we read section 2.5.2-2.5.3: start at full autonomy; after
    a trial that ended in a fault of an *autonomous* module, hand one more subtask to the human
    (A_L - 1: "the most-failing autonomous modules are replaced with manual operation"); after a
    fault of a *manual* module, give one back (A_L + 1); after a success, stay (win-stay,
    lose-shift). A_L is changed between trials only (``autonomy_level`` answers before the first
    subtask of a trial)."""

    def __init__(self, maximum: int) -> None:
        self.maximum = maximum
        self.a_l = maximum
        self.pending: int | None = None

    def after(self, fault_mode: str | None) -> None:
        if fault_mode == "autonomous":
            self.a_l = max(0, self.a_l - 1)
        elif fault_mode == "manual":
            self.a_l = min(self.maximum, self.a_l + 1)
        self.pending = self.a_l


def _make_rule_interface(rule: LoseShiftOperator):
    from vaplan.runtime import OperatorInterface

    class _Rule(OperatorInterface):
        def autonomy_level(self, current, *, maximum, subtask=None):
            if rule.pending is not None:
                v, rule.pending = rule.pending, None
                return v
            return None

    return _Rule()


def return_to_imaging_pose(st) -> float:
    """Bring the arm of trial state ``st`` back to the imaging pose (gripper open, up to the imaging
    height, roll back to 0, then across to the centre) in the simulator; forget the trial's target
    and track (the pick starts again). Returns the simulated seconds it took."""
    import numpy as np

    from vaplan.sim.cell.world import CONTROL_DT, IMAGING_HEIGHT

    cell = st.cell
    t0 = cell.time
    cell.set_gripper(False)
    cell.hold()
    cell.advance(max(1, int(round(0.5 / CONTROL_DT))))

    def servo(axis: int, goal: float, speed: float, tol: float) -> None:
        for _ in range(int(60.0 / CONTROL_DT)):
            err = goal - cell.pose[axis]
            if abs(err) <= tol:
                break
            v = max(-speed, min(speed, 4.0 * err))
            cmd = [0.0, 0.0, 0.0, 0.0]
            cmd[axis] = v
            cell.command(*cmd)
            cell.advance(1)

    servo(2, IMAGING_HEIGHT, HOME_SPEED, 2e-3)
    servo(3, 0.0, HOME_ROLL_SPEED, 1e-2)
    servo(0, 0.0, HOME_SPEED, 2e-3)  # roll 0: the camera frame is the world frame
    servo(1, 0.0, HOME_SPEED, 2e-3)
    cell.hold()
    cell.advance(max(1, int(round(0.5 / CONTROL_DT))))  # what fell settles
    # the pick starts again from the scene as it now lies: the outcome detector's reference too
    n_obj = len(cell.scene.objects)
    cell.initial_z = np.array([cell.object_position(i)[2] for i in range(n_obj)])
    cell.initial_xy = np.array([cell.object_position(i)[:2] for i in range(n_obj)])
    st.target = st.estimate = st.op_target = None
    st.lifted = False
    return cell.time - t0


def _homing(mods_cls):
    """``mods_cls`` (the cell's module provider) whose ``home`` node is the timed return to the
    imaging pose."""
    import hashlib

    from vaplan.runtime import Success
    from vaplan.sim.cell import Cell, generate_cell_scene

    class HomingCellModules(mods_cls):
        homes: dict[str, int] = {}

        def execute(self, ctx, mode: str):
            if ctx.node == "home":
                st = self._state(ctx)
                k = self.homes.get(ctx.trial_id, 0) + 1
                self.homes = {ctx.trial_id: k}
                t0 = st.clock0 + st.cell.time
                took = return_to_imaging_pose(st)
                ctx.features.update(clock=[round(t0, 4), round(t0 + took, 4)], processing=0.0)
                # the experimenter lays the workspace out again after a hard fault (a new layout
                # of the condition), so a restarted pick is an independent attempt
                self._finish(st)
                seed = int.from_bytes(hashlib.sha256(f"{self.seed}/{ctx.trial_id}/restart/{k}".encode()).digest()[:4],
                                      "little")
                scene = generate_cell_scene(self.condition, seed=seed % 2**31)
                self.state = type(st)(ctx.trial_id, Cell(scene, width=self.width, height=self.height),
                                      clock0=t0 + took)
                return Success(ctx.successors[0], took)
            # a restarted pick is a new attempt: fresh sensor and operator noise (the provider draws
            # it from the context's attempt number, which counts restarts at the start node only)
            k = self.homes.get(ctx.trial_id, 0)
            if not k:
                return super().execute(ctx, mode)
            attempt = ctx.attempt
            ctx.attempt = attempt + k
            try:
                return super().execute(ctx, mode)
            finally:
                ctx.attempt = attempt

    return HomingCellModules


def _run_job(job: dict) -> dict:
    """Run a list of trials in this process; return the recorded rows and per-trial results."""
    from vaplan.model import parse_task
    from vaplan.runtime import Executive, FailureHandling, MemoryRecorder
    from vaplan.sim.cell.modules import CellModules
    from vaplan.sim.cell.operators import make_cell_operators

    task = parse_task(job["task"], source=job["source"], warn=False)
    ops = {o.name: o for o in make_cell_operators(job["m"], seed=job["seed"])}
    provider = _homing(CellModules) if "home" in task.nodes else CellModules
    mods = provider(job["condition"], seed=job["seed"], operators=ops)
    failure = FailureHandling(max_retries=MAX_RETRIES, max_failures=job.get("max_restarts", MAX_RESTARTS))
    rec = MemoryRecorder()
    results = []
    t0 = time.perf_counter()
    if job.get("rule"):
        # one operator choosing A_L between their trials (Ch. 2)
        k = len(__import__("vaplan").vap(task).ranking)
        rule = LoseShiftOperator(k)
        ex = Executive(task, _policy(("vap", k)), modules=mods, recorder=rec, operator=_make_rule_interface(rule),
                       failure=failure)
    else:
        rule = None
        ex = Executive(task, _policy(job["spec"]), modules=mods, recorder=rec, failure=failure)
    for tid, op, idx in job["trials"]:
        a_l = rule.a_l if rule is not None else None
        n0 = len(rec.events)
        r = ex.run_trial(trial_id=tid, operator_id=op, condition=job["condition"], trial_index=idx)
        last = rec.events[-1] if len(rec.events) > n0 else None
        fault_mode = last["mode"] if last is not None and r.result in ("fault", "aborted") else None
        fault_sub = last["subtask"] if fault_mode else None
        results.append({"trial_id": tid, "operator": op, "trial_index": idx, "result": r.result, "cost": r.cost,
                        "level": r.level, "plan": list(r.plan), "a_l": a_l, "fault_mode": fault_mode,
                        "fault_subtask": fault_sub, "fault_reason": last["reason"] if fault_mode else None,
                        "restarts": int(getattr(r, "failures", 0) or 0),
                        "reasons": [e["reason"] for e in rec.events[n0:] if e["result"] == "fault" and e["reason"]]})
        if rule is not None:
            rule.after(fault_mode)
    mods.close()
    ex.close()
    return {"trials": list(rec.trials.values()), "events": rec.events, "logs": rec.logs, "results": results,
            "sim_seconds": mods.sim_seconds, "wall": time.perf_counter() - t0, "frames": mods.frames}


class _Runner:
    def __init__(self, recorder, *, condition: str, m: int, seed: int, workers: int,
                 progress: Callable[[str, int, int], None] | None, max_restarts: int = MAX_RESTARTS) -> None:
        self.recorder = recorder
        self.max_restarts = max_restarts
        self.condition = condition
        self.m = m
        self.seed = seed
        self.workers = workers
        self.progress = progress
        self.sim_seconds = 0.0
        self.wall = 0.0
        self.frames = 0
        self.pool: ProcessPoolExecutor | None = None

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown()
            self.pool = None

    def run(self, label: str, task, spec, trials: list[tuple[str, str, int]], *, rule: bool = False) -> list[dict]:
        """Run ``trials`` [(trial_id, operator, trial_index)]; ``rule``: one job per operator."""
        from vaplan.model import task_to_dict

        base = {"task": task_to_dict(task), "source": task.source or task.name, "m": self.m, "seed": self.seed,
                "condition": self.condition, "spec": spec, "rule": rule, "max_restarts": self.max_restarts}
        from vaplan.sim._experiment import trial_chunks

        chunks = trial_chunks(trials, per_operator=rule, workers=self.workers, max_size=8)
        jobs = [dict(base, trials=c) for c in chunks]
        out: list[dict] = []
        done = 0
        if self.progress:
            self.progress(label, 0, len(trials))

        def take(res):
            nonlocal done
            self.recorder.write_batch(res["trials"], res["events"], res["logs"])
            out.extend(res["results"])
            self.sim_seconds += res["sim_seconds"]
            self.wall += res["wall"]
            self.frames += res["frames"]
            done += len(res["results"])
            if self.progress:
                self.progress(label, done, len(trials))

        if self.workers > 1 and len(jobs) > 1:
            if self.pool is None:
                import multiprocessing as mp

                ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
                self.pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)
            for res in self.pool.map(_run_job, jobs):
                take(res)
        else:
            for j in jobs:
                take(_run_job(j))
        return out


# ---------------------------------------------------------------------------------------------
# fitting helpers
# ---------------------------------------------------------------------------------------------


def pool_by_subtask(task, fit_result) -> tuple[Any, dict[tuple[str, str], dict]]:
    """Pool the fitted modes of nodes labelling the same subtask and mode (n-weighted success
    probability and cost; single-outcome groups) and write the pooled numbers to the nodes of that
    subtask and mode the data never reached (``n = 0``); observed nodes keep their own fit (P2 at
    the imaging height and P2 next to the object are different executions).

    Returns the task and ``{(subtask, mode): {"n", "p", "cost"}}``."""
    acc: dict[tuple[str, str], list] = {}
    for mf in fit_result.modes:
        node = task.nodes[mf.node]
        if node.subtask is None or node.kind != "assignable" or mf.n == 0:
            continue
        md = node.modes[mf.mode]
        if md.cost == 0 and len(md.groups[0].outcomes) == 1 and mf.cost == 0:
            continue  # the zero-cost dispatch of an autonomous P1 into P3
        p = sum(o.p for o in mf.groups[0]) if mf.groups else 0.0
        acc.setdefault((node.subtask, mf.mode), []).append((mf.n, p, mf.cost))
    pooled = {}
    for key, rows in acc.items():
        n = sum(r[0] for r in rows)
        pooled[key] = {"n": n, "p": sum(r[0] * r[1] for r in rows) / n, "cost": sum(r[0] * r[2] for r in rows) / n}
    seen = {(mf.node, mf.mode) for mf in fit_result.modes if mf.n > 0}
    values: dict[str, float] = {}
    for nid, node in task.nodes.items():
        if node.kind != "assignable" or node.subtask is None:
            continue
        for mode, md in node.modes.items():
            if (nid, mode) in seen:
                continue
            got = pooled.get((node.subtask, mode))
            if got is None or (md.cost == 0 and node.subtask == "P1" and mode == "autonomous" and len(md.groups[0].outcomes) == 1
                               and task.nodes[md.groups[0].outcomes[0].to].subtask == "P3"):
                continue
            if len(md.groups) != 1 or len(md.groups[0].outcomes) != 1:
                continue
            values[f"nodes.{nid}.{mode}.cost"] = round(max(got["cost"], 0.0), 6)
            values[f"nodes.{nid}.{mode}.next[0].p"] = round(min(max(got["p"], 1e-6), 1.0), 6)
    return (task.with_values(values) if values else task), pooled


def _order_variant(task, first: str):
    """The skeleton with the other P2/P4 order made expensive, so the executive takes ``first``."""
    other = "height_first" if first == "roll_first" else "roll_first"
    return task.with_values({f"nodes.{other}.{m}.cost": 1000.0 for m in task.nodes[other].modes})


def _module_numbers(task, mode: str, pooled) -> tuple[dict[str, float], dict[str, float]]:
    """Per subtask: success probability and time of its ``mode`` module -- pooled over the nodes
    labelled with it (Tables 6.1/6.2), or, never executed in the data, the skeleton's placeholder
    in ``task`` (``module_n`` in the summary is 0 for them)."""
    rate, tm = {}, {}
    for s in task.switchable:
        if (s, mode) in pooled:
            rate[s] = float(pooled[(s, mode)]["p"])
            tm[s] = float(pooled[(s, mode)]["cost"])
            continue
        for node in task.nodes.values():
            md = node.modes.get(mode)
            if node.subtask != s or md is None or node.kind != "assignable":
                continue
            if md.cost == 0 and any(task.nodes[o.to].subtask == "P3" for g in md.groups for o in g.outcomes):
                continue
            rate[s] = float(sum(o.p for o in md.groups[0].outcomes))
            tm[s] = float(md.cost)
            break
    return rate, tm


def _chain_with(chain, pooled: dict[tuple[str, str], dict]):
    values = {}
    for nid, node in chain.nodes.items():
        if node.kind != "assignable":
            continue
        for mode in node.modes:
            got = pooled.get((node.subtask, mode))
            if got is not None:
                values[f"nodes.{nid}.{mode}.cost"] = round(max(got["cost"], 0.0), 6)
                values[f"nodes.{nid}.{mode}.next[0].p"] = round(min(max(got["p"], 1e-6), 1.0), 6)
    return chain.with_values(values) if values else chain


# ---------------------------------------------------------------------------------------------
# the experiment
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`run_experiment` measured (``summary`` is ``DIR/summary.json``)."""

    summary: dict
    out: str
    seconds: float
    sim_seconds: float
    extra: dict = field(default_factory=dict, repr=False)


def _mean(xs):
    return math.fsum(xs) / len(xs) if xs else None


def _var(xs):
    if len(xs) < 2:
        return 0.0 if xs else None
    m = _mean(xs)
    return math.fsum((x - m) ** 2 for x in xs) / (len(xs) - 1)


def run_experiment(condition: str, *, operators: int, trials: int, out: str | os.PathLike, seed: int = 0,
                   workers: int | None = None, progress: Callable[[str, int, int], None] | None = None,
                   chapter2: bool = True, max_restarts: int = MAX_RESTARTS) -> ExperimentResult:
    """Run the Ch. 6 (and Ch. 2) experiment for ``condition`` (see the module docstring).

    Parameters
    ----------
    condition : "uncluttered" | "cluttered"
    operators : int
        Simulated operators M >= 1 (:func:`vaplan.sim.cell.make_cell_operators`).
    trials : int
        N >= 1 trials per operator in each phase (data rounds, each in both P2/P4 orders; each level;
        each A_L).
    max_restarts : int
        Restarts (failure transitions) per trial before it ends as an abort (>= 0).
    workers : int or None
        Worker processes (>= 1; default ``min(2, CPUs)``).
    out : path
        Output directory (created).
    """
    from vaplan.sim.cell.world import CONDITIONS

    if condition not in CONDITIONS:
        raise InputError(f"unknown condition {condition!r}; expected uncluttered or cluttered", place="--condition")
    operators = check_int(operators, "operators", low=1, place="--operators")
    trials = check_int(trials, "trials", low=1, place="--trials")
    max_restarts = check_int(max_restarts, "max_restarts", low=0, place="--max-restarts")
    workers = check_int(workers, "workers", low=1, allow_none=True, place="--workers")
    from vaplan.sim._experiment import open_run
    from vaplan.sim.cell import skeleton

    out, rec = open_run(out)
    t_start = time.perf_counter()
    store = rec.forward
    workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))
    runner = _Runner(rec, condition=condition, m=operators, seed=seed, workers=workers, progress=progress,
                     max_restarts=max_restarts)
    ops = [f"op{i + 1}" for i in range(operators)]
    sk = skeleton()

    def ids(prefix):
        return [(f"{prefix}-{op}-{k:03d}", op, k) for k in range(1, trials + 1) for op in ops]

    try:
        summary = _phases(runner, store, sk, ids, condition=condition, operators=operators, trials=trials, seed=seed,
                          out=out, chapter2=chapter2)
    finally:
        runner.close()
    seconds = time.perf_counter() - t_start
    summary["timing"] = {"wall_seconds": seconds, "worker_seconds": runner.wall, "sim_seconds": runner.sim_seconds,
                         "real_time_factor": runner.sim_seconds / runner.wall if runner.wall > 0 else None,
                         "frames": runner.frames, "workers": workers}
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2, default=float)
    from vaplan.sim.cell.report import write_report

    write_report(summary, os.path.join(out, "report.html"))
    rec.close()
    if store is not None and hasattr(store, "close"):
        store.close()
    return ExperimentResult(summary, out, seconds, runner.sim_seconds)


def _phases(runner, store, sk, ids, *, condition, operators, trials, seed, out, chapter2) -> dict:
    import vaplan
    from vaplan.data import compare, fit
    from vaplan.sim.cell import chain_skeleton

    # (1) autonomous-only, manual-only and operator-selects trials, every round in both orders (P2
    # first, P4 first: the executive follows the cheaper order; a variant of the skeleton makes the
    # other order expensive, so every node is observed -- the events are the cell's own). Both
    # orders are run at every trial index of every operator, as each level runs them: with one order
    # in the odd rounds and the other in the even ones, the nodes of the order seen later on the
    # learning curve looked cheaper, the Model II choice took that order, and the levels then ran it
    # from the operators' first trial on, measured above the prediction wherever P2 or P4 was manual.
    def both_orders(label, plan, prefix):
        rs = []
        for order, tag in (("roll_first", "p2first"), ("height_first", "p4first")):
            rs += runner.run(f"{label} ({order.replace('_', ' ')})", _order_variant(sk, order), ("plan", plan),
                             ids(f"{prefix}-{tag}"))
        return rs

    r_auto = both_orders("autonomous-only", _AUTO_ALL, "data-auto")
    r_man = both_orders("manual-only", (), "data-manual")
    r_sel = both_orders("operator-selects", ("P1",), "data-select")
    pc = __import__("pyarrow.compute", fromlist=["compute"])
    events = store.events()
    data_events = events.filter(pc.starts_with(events.column("trial_id"), "data-"))
    # (2) fit
    fr = fit(sk, data_events, warn=False)
    fitted, pooled = pool_by_subtask(fr.task, fr)
    vaplan.write_task(fitted, os.path.join(out, "fitted.yaml"),
                      header=f"Fitted from the simulated cell, condition {condition}, M={operators}, N={trials}")
    # (3) ladder and optimum
    ladder = vaplan.levels(fitted)
    best = vaplan.optimum(fitted)
    # (4) every level's plan
    level_results = {}
    for lv in ladder.levels:
        level_results[lv.level] = runner.run(f"level {lv.level}", fitted, ("level", lv.level), ids(f"level{lv.level}"))
    events = store.events()
    lev_events = events.filter(pc.starts_with(events.column("trial_id"), "level"))
    # (5) predicted vs measured
    cmp = compare(fitted, lev_events)
    rows = [{"level": r.level, "predicted": r.predicted, "measured": r.measured, "n": r.n,
             "stderr": r.stderr, "autonomous": list(ladder.levels[r.level].autonomous)} for r in cmp.levels]
    sub_ids = list(sk.switchable)
    auto_rate, auto_time = _module_numbers(fitted, "autonomous", pooled)
    man_rate, man_time = _module_numbers(fitted, "manual", pooled)
    summary = {
        "condition": condition,
        "optimal_level": ladder.optimal_level,
        "levels": rows,
        "average_error": cmp.average_error,
        "autonomous_success": auto_rate,
        "manual_success": man_rate,
        "autonomous_time": auto_time,
        "manual_time": man_time,
        "module_n": {f"{s}/{m}": pooled.get((s, m), {"n": 0})["n"] for s in sub_ids for m in ("autonomous", "manual")},
        "optimum": {"autonomous": list(best.autonomous), "expected_cost": best.expected_cost},
        "ladder": [{"level": lv.level, "switched": lv.switched, "autonomous": list(lv.autonomous),
                    "expected_cost": lv.expected_cost} for lv in ladder.levels],
        "operators": operators,
        "trials": trials,
        "seed": seed,
        "data_trials": {"autonomous": _outcomes(r_auto), "manual": _outcomes(r_man), "operator_selects": _outcomes(r_sel)},
        "faults": dict(Counter(x for rs in (r_auto, r_man, r_sel) for r in rs for x in r["reasons"])),
        "restarts": {"data": sum(r["restarts"] for rs in (r_auto, r_man, r_sel) for r in rs),
                     "levels": sum(r["restarts"] for rs in level_results.values() for r in rs)},
        "capped": sum(r["result"] == "aborted" for rs in (r_auto, r_man, r_sel, *level_results.values()) for r in rs),
        "home_time": _home_time(fitted),
    }
    # (6) Chapter 2: VAP with fixed A_L vs operators choosing A_L
    if chapter2:
        chain = _chain_with(chain_skeleton(), pooled)
        vap = vaplan.vap(chain)
        k = len(vap.ranking)
        fixed = {}
        for a_l in range(k, -1, -1):
            rs = runner.run(f"VAP A_L={a_l}", chain, ("vap", a_l), ids(f"vap{a_l}"))
            fixed[a_l] = rs
        chosen = runner.run("VAP operator-chosen A_L", chain, ("vap", k), ids("vapop"), rule=True)
        summary["chapter2"] = _chapter2(vap, fixed, chosen)
    return summary


def _home_time(task) -> float | None:
    """The fitted cost of the return to the imaging pose (None without a ``home`` node)."""
    node = task.nodes.get("home")
    return None if node is None else float(next(iter(node.modes.values())).cost)


def _outcomes(rs: list[dict]) -> dict:
    n = len(rs)
    ok = sum(r["result"] == "success" for r in rs)
    return {"n": n, "success": ok, "mean_cost": _mean([r["cost"] for r in rs]),
            "first_attempt_success": sum(r["result"] == "success" and r["restarts"] == 0 for r in rs)}


def _chapter2(vap, fixed: dict[int, list[dict]], chosen: list[dict]) -> dict:
    """Tables 2.1-2.3: completion time mean (variance) and failure rate per fixed A_L; the
    operator-chosen run's faults, time per item and favoured A_L."""
    t21, t22 = {}, {}
    for a_l, rs in sorted(fixed.items()):
        costs = [r["cost"] for r in rs]
        t21[a_l] = {"mean": _mean(costs), "variance": _var(costs), "n": len(rs)}
        t22[a_l] = sum(r["result"] != "success" for r in rs) / len(rs)
    levels = [r["a_l"] for r in chosen]
    half = levels[len(levels) // 2:] or levels
    fav = Counter(half).most_common()
    favoured = min((a for a, c in fav if c == fav[0][1]), default=None) if fav else None
    costs = [r["cost"] for r in chosen]
    best_fixed = min(t21, key=lambda a: t21[a]["mean"]) if t21 else None
    return {
        "ranking": list(vap.ranking),
        "a_l_meaning": "number of subtasks, in VAP ranking order, run autonomously (Alg. 2.1)",
        "table_2_1": {str(a): v for a, v in t21.items()},
        "table_2_2": {str(a): v for a, v in t22.items()},
        "table_2_3": {"faults": sum(r["result"] != "success" for r in chosen) / len(chosen),
                      "time_per_item": _mean(costs), "favoured_a_l": favoured, "n": len(chosen),
                      "a_l_counts": {str(a): c for a, c in sorted(Counter(levels).items())}},
        "best_fixed_a_l": best_fixed,
    }


def print_progress(label: str, done: int, total: int, *, stream=None) -> None:
    """A one-line text progress bar on stderr (``\\r``-updated)."""
    stream = stream or sys.stderr
    width = 24
    fill = int(width * done / total) if total else width
    stream.write(f"\r{label:<26} [{'#' * fill}{'.' * (width - fill)}] {done}/{total}")
    if done >= total:
        stream.write("\n")
    stream.flush()
