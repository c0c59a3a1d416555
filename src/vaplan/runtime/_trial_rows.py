"""The rows a trial writes to the recorder: its trial row, one event per execution, and the hold
rows (time held, on the trial's timeline, never charged to the cost)."""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import TYPE_CHECKING

from vaplan.model import HOLD
from vaplan.runtime.outcomes import SUCCESS

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.runtime._context import ExecutionContext
    from vaplan.runtime._control import HeldPiece
    from vaplan.runtime._module_calls import Times
    from vaplan.runtime._trial import TrialRun

__all__ = ["open_trial", "close_trial", "record_execution", "record_holds"]


def open_trial(trial: TrialRun) -> None:
    """Start the trial's timeline now and write its trial row (the task bound first, when the
    recorder keeps task identities)."""
    executive = trial.executive
    policy = executive.policy
    trial.cursor = wall0 = time.time()
    bind = getattr(executive.recorder, "bind_task", None)
    if bind is not None:
        bind(trial.trial_id, trial.task)
    executive.recorder.begin_trial({
        "trial_id": trial.trial_id, "task": trial.task.name, "policy": policy.name, "level": policy.level,
        "plan": trial.plan_text, "operator": trial.operator_id, "condition": trial.condition,
        "trial_index": trial.trial_index, "wall_start": wall0, "mono_start": time.monotonic()})


def close_trial(trial: TrialRun) -> None:
    """End the trial row with the level and plan the trial finished under (A_L may change between
    subtasks; every event keeps the level and plan it ran under)."""
    executive = trial.executive
    policy = executive.policy
    executive.recorder.end_trial(trial.trial_id, status=trial.status, result=trial.result, cost=trial.cost,
                                 wall_end=time.time(), mono_end=time.monotonic(), n_events=trial.n_events,
                                 level=policy.level, plan=",".join(policy.plan))


def record_execution(trial: TrialRun, ctx: ExecutionContext, duration: float | None, times: Times, result: str,
                     next_node: str | None, reason: str | None, outcome_cost: float | None,
                     failure_cost: float | None) -> None:
    """Write one execution's event (on the trial's timeline) and tell the observers; the time
    held during it follows as hold rows, outside the execution's measured duration."""
    executive = trial.executive
    wall0, wall1, mono0, mono1 = times
    spans = trial.control.spans
    held = spans.take(mono0, mono1) if spans.pending else ()
    if duration is None:
        duration = max(0.0, mono1 - mono0 - sum(piece[1] - piece[0] for piece in held))
    start = trial.cursor
    trial.cursor = end = start + duration
    trial.cost += duration
    event = {
        "trial_id": trial.trial_id, "operator": trial.operator_id, "condition": trial.condition,
        "trial_index": trial.trial_index, "node": ctx.node, "subtask": ctx.subtask, "mode": ctx.mode,
        "start": start, "end": end, "result": result, "next_node": next_node, "level": executive.policy.level,
        "plan": trial.plan_text, "features": ctx.features or None, "policy": trial.policy_name,
        "attempt": trial.attempt, "group_index": ctx.group, "reason": reason, "wall_start": wall0,
        "wall_end": wall1, "mono_start": mono0, "mono_end": mono1, "outcome_cost": outcome_cost,
        "failure_cost": failure_cost,
    }
    executive.recorder.add_event(event)
    trial.n_events += 1
    if held:
        record_holds(trial, ctx.node, ctx.subtask, held)
    observers = trial.observers
    if observers.handles:
        observers.finished(ctx, event)


def record_holds(trial: TrialRun, node: str, subtask: str | None, pieces: Iterable[HeldPiece]) -> None:
    """Write a hold row per held piece on the trial's timeline (never charged to the cost)."""
    executive = trial.executive
    for mono0, mono1, wall0, wall1, reason in pieces:
        start = trial.cursor
        trial.cursor = end = start + (mono1 - mono0)
        executive.recorder.add_event({
            "trial_id": trial.trial_id, "operator": trial.operator_id, "condition": trial.condition,
            "trial_index": trial.trial_index, "node": node, "subtask": subtask, "mode": HOLD,
            "start": start, "end": end, "result": SUCCESS, "next_node": None, "level": executive.policy.level,
            "plan": trial.plan_text, "features": None, "policy": trial.policy_name, "attempt": trial.attempt,
            "group_index": None, "reason": reason, "wall_start": wall0, "wall_end": wall1, "mono_start": mono0,
            "mono_end": mono1, "outcome_cost": None, "failure_cost": None,
        })
        trial.n_events += 1
