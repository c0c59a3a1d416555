"""Running a study's trials: one slot through the real executive (:func:`run_slot`), and the pilot
(:func:`pilot`): the whole protocol with simulated operators on the simulated cell.

A slot runs the protocol's task under its plan's fixed subtasks (training, data) or the fitted task
under VAP+ at the slot's level (validation), recorded into ``DIR/trials.db`` with the slot's run id,
operator, condition and trial index (the store's ``level`` and ``plan`` columns are the executive's);
the ledger marks the attempt ``done`` only once the trial is in the store.

The pilot's operators are the cell's simulated operators (``op1..opN`` of the cell's operator model,
the i-th standing for the protocol's i-th id): :class:`~vaplan.sim.picking.pick_experiment.PickingBatch`'s
and :class:`~vaplan.sim.disinfection.door_experiment.DoorBatch`'s providers on the MuJoCo cells;
on ``cell: sampled``, :class:`~vaplan.sim.sampled.SimulatedModules` drawing from the task file's
own numbers with :func:`~vaplan.sim.sampled.make_operators`. It runs phase by phase over all
operators (the pooled fit needs every operator's data before validation), answers each block's
questionnaires with :func:`~vaplan.study.questionnaires.simulated_answers` (a seeded workload model:
raw TLX rising with the block's manual share, its time and its failures; stored like a person's
answers) and resumes like a session: attempts left ``running`` are marked ``interrupted`` and their
slots run again.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from vaplan.errors import InputError
from vaplan.study.schedule import Slot

__all__ = ["run_slot", "pilot", "simulated_modules", "failure_caps", "PilotResult", "answer_block"]


def failure_caps(cell: str) -> tuple[int, int]:
    """``(max_retries, max_failures)`` of the cell's experiments (the sampled cell: 3, 30)."""
    if cell in ("uncluttered", "cluttered"):
        from vaplan.sim.picking.pick_experiment import MAX_RESTARTS, MAX_RETRIES

        return MAX_RETRIES, MAX_RESTARTS
    if cell == "disinfection":
        from vaplan.sim.disinfection.door_experiment import MAX_FAILURES, MAX_RETRIES

        return MAX_RETRIES, MAX_FAILURES
    return 3, 30


def _refuse_robot(protocol) -> None:
    if protocol.cell == "ros1":
        raise InputError("a pilot runs simulated operators on a simulated cell; this protocol runs a ROS 1 robot",
                         source=protocol.source, place="cell")


def simulated_modules(protocol, *, seed: int, condition: str | None = None):
    """The pilot's module provider: the cell's simulated operators under the protocol's ids.

    Parameters
    ----------
    protocol : Protocol
    seed : int
        Seeds the operators' skills and the layouts.
    condition : str, optional
        The condition's cell (:meth:`Protocol.cell_of`; default the protocol's cell).

    Returns
    -------
    module provider
    """
    cell = protocol.cell if condition is None else protocol.cell_of(condition)
    task, ids = protocol.task, protocol.operators
    n = len(ids)
    _refuse_robot(protocol)
    if cell in ("uncluttered", "cluttered"):
        from vaplan.sim.picking.pick_experiment import PickingBatch

        mods = PickingBatch(seed=seed, operators=n, condition=cell).provider(task)
    elif cell == "disinfection":
        from vaplan.sim.disinfection.door_experiment import DoorBatch

        mods = DoorBatch(seed=seed, operators=n).provider(task)
    else:
        from vaplan.sim.sampled import SimulatedModules, make_operators

        mods = SimulatedModules(task, seed=seed, operators={f"op{i + 1}": o for i, o in
                                                            enumerate(make_operators(n, seed=seed))})
    sim_ops = mods.operators
    mods.operators = {op: sim_ops[f"op{i + 1}"] for i, op in enumerate(ids)}
    return mods


def run_slot(study, slot: Slot, modules, recorder, *, stop: Callable[[Any], None] | None = None) -> dict:
    """Run ``slot`` once through the executive into ``recorder`` and mark it in the ledger.

    Parameters
    ----------
    study : Study
    slot : Slot
    modules : module provider
    recorder : Recorder
        The study's trial store (``open_recorder(DIR/trials.db, durability="trial")``).
    stop : callable, optional
        Given the executive before the trial starts (a console keeps it to stop the trial).

    Returns
    -------
    dict
        ``run_id``, ``cost``, ``outcome``, ``level``, ``plan`` and ``wall`` (seconds).
    """
    from vaplan.runtime import Executive, FailureHandling
    from vaplan.sim.trial_runner import TrialBatch

    task, spec, auto = study.trial_spec(slot)
    retries, failures = failure_caps(study.protocol.cell)
    run_id = study.begin(slot, auto)
    t0 = time.perf_counter()
    try:
        ex = Executive(task, TrialBatch(spec=spec).policy(task), modules=modules, recorder=recorder,
                       failure=FailureHandling(max_retries=retries, max_failures=failures))
        if stop is not None:
            stop(ex)
        r = ex.run_trial(trial_id=run_id, operator_id=slot.operator, condition=study.condition_of(slot),
                         trial_index=slot.trial_index)
        ex.close()
    except BaseException:
        study.interrupt(run_id)
        raise
    outcome = "stopped" if r.result == "stopped" else r.result
    study.finish(run_id, cost=r.cost, outcome=outcome)
    return {"run_id": run_id, "cost": r.cost, "outcome": outcome, "level": r.level, "plan": list(r.plan),
            "wall": time.perf_counter() - t0}


def answer_block(study, slot: Slot, *, seed: int) -> int:
    """Answer the questionnaires ``slot``'s block owes with the simulated operator (the block is done
    when ``slot`` is its last trial and done); how many forms were answered.

    Parameters
    ----------
    study : Study
    slot : Slot
        A block's last slot.
    seed : int
        Seeds the answers' noise (with the block and the form).

    Returns
    -------
    int
    """
    import random

    from vaplan.study.questionnaires import simulated_answers

    phase = study.protocol.phase(slot.phase)
    done = study.done()
    if phase is None or not phase.questionnaires or not slot.last_of_block or slot.trial_id not in done:
        return 0
    owed = [q for q in phase.questionnaires if not study.answered(slot.operator, slot.block, q)]
    if not owed:
        return 0
    mine = [s for s in study.slots[slot.operator] if s.trial_id in done]
    block = [s for s in mine if s.block == slot.block]
    n_sw = max(1, len(study.protocol.task.switchable))
    manual = sum(1 - len(study.trial_spec(s)[2]) / n_sw for s in block) / len(block)
    mean_all = sum(done[s.trial_id]["cost"] for s in mine) / len(mine)
    mean_block = sum(done[s.trial_id]["cost"] for s in block) / len(block)
    failed = sum(done[s.trial_id]["outcome"] != "success" for s in block) / len(block)
    for form in owed:
        rng = random.Random(f"vaplan-pilot-answers-{seed}-{slot.operator}-{slot.block}-{form}")
        study.answer(slot.operator, slot.block, form,
                     simulated_answers(study.protocol, form, operator=slot.operator, manual_share=manual,
                                       time_ratio=mean_block / mean_all if mean_all > 0 else 1.0,
                                       failure_share=failed, rng=rng))
    return len(owed)


class PilotResult(dict):
    """The pilot's numbers: ``trials`` (run now), ``skipped`` (done before), ``interrupted`` (attempts
    found cut short), ``wall_seconds``, ``session_seconds`` (per operator: the sum of their trials'
    times)."""


def pilot(study, *, seed: int | None = None, progress: Callable[[str, int, int], None] | None = None,
          limit: int | None = None, answers: bool = True) -> PilotResult:
    """Run every unrun slot of ``study`` with simulated operators (see the module docstring).

    Parameters
    ----------
    study : Study
    seed : int, optional
        Default: the protocol's seed.
    progress : callable, optional
        ``progress(label, done, total)`` after each trial.
    limit : int, optional
        Stop after this many trials (a pilot cut short, resumable).
    answers : bool, default True
        Answer the blocks' questionnaires with the simulated operators (False: leave them owed, as
        for a person to fill).

    Returns
    -------
    PilotResult
    """
    from vaplan.runtime import open_recorder
    from vaplan.study.session import STORE

    proto = study.protocol
    seed = proto.seed if seed is None else seed
    _refuse_robot(proto)
    interrupted = study.interrupt_running()
    providers: dict[str, Any] = {}  # one per simulated cell the conditions run on
    rec = open_recorder(study.path(STORE), durability="trial")
    t0 = time.perf_counter()
    ran = skipped = 0
    total = sum(len(ss) for ss in study.slots.values())
    try:
        for ph in proto.phases:
            for op in proto.operators:
                for slot in study.slots[op]:
                    if slot.phase != ph.name:
                        continue
                    if slot.trial_id in study.done():
                        skipped += 1
                        if answers:
                            answer_block(study, slot, seed=seed)
                        continue
                    if limit is not None and ran >= limit:
                        raise _Limit
                    if slot.phase == "validation" and study.fit_for(op, slot.condition) is None:
                        study.fit()
                    cell = proto.cell_of(study.condition_of(slot))
                    if cell not in providers:
                        providers[cell] = simulated_modules(proto, seed=seed, condition=study.condition_of(slot))
                    run_slot(study, slot, providers[cell], rec)
                    if answers:
                        answer_block(study, slot, seed=seed)
                    ran += 1
                    if progress:
                        progress(f"{ph.name} {op}", ran + skipped, total)
    except _Limit:
        pass
    finally:
        for mods in providers.values():
            close = getattr(mods, "close", None)
            if close is not None:
                close()
        rec.close()
    done = study.done()
    sessions = {op: sum(done[s.trial_id]["cost"] for s in ss if s.trial_id in done)
                for op, ss in study.slots.items()}
    return PilotResult(trials=ran, skipped=skipped, interrupted=interrupted, wall_seconds=time.perf_counter() - t0,
                       session_seconds=sessions)


class _Limit(Exception):
    pass
