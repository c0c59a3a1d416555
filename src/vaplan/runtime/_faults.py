"""What a hard fault does (a failure transition, a reset, a hand-over to the operator, the end),
the recovery modules, and the per-trial caps that turn a loop into an abort.

The rules are the module docstring of :mod:`vaplan.runtime.executive`; :class:`FailureHandling`
is re-exported there.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from vaplan._checks import check_choice, check_int
from vaplan.errors import PlanError
from vaplan.model import MANUAL, RECOVERY, Node
from vaplan.runtime._context import ExecutionContext
from vaplan.runtime._module_calls import ModuleTimeout
from vaplan.runtime._trial_rows import record_execution
from vaplan.runtime.outcomes import ABORTED, FAULT, SUCCESS, Fault

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.runtime._module_calls import Times
    from vaplan.runtime._module_table import ModuleEntry
    from vaplan.runtime._transitions import Transitions
    from vaplan.runtime._trial import TrialRun

__all__ = ["FailureHandling", "follow_fault", "abort", "visit_cap_reached"]

_FAULT_MODES = ("end", "reset", "operator")
_wall = time.time
_mono = time.monotonic


@dataclass(frozen=True)
class FailureHandling:
    """What a hard fault does, and the per-trial caps that turn a loop into an abort.

    Parameters
    ----------
    on_fault : {"end", "reset", "operator"}
        For a fault in a group *without* ``failure_to`` (a terminal failure in the task file):
        ``end`` (default): the trial ends, charged the failure cost. ``reset``: start again from the
        start node (a new attempt of the same trial). ``operator``: re-run the node with its manual
        module (the operator takes over). A group with ``failure_to`` always follows it.
    max_attempts : int
        Cap on resets per trial (``reset``) or hand-overs per node (``operator``); past it the fault
        ends the trial.
    max_retries : int or None
        Retries allowed for one execution before the next retry counts as a fault (``None``: no cap).
    max_failures : int or None
        Failure transitions (faults that continue at a ``failure_to`` node) allowed per trial; the
        next fault past it is terminal, charged its failure cost, and the trial is ``aborted``.
    max_visits : int or None
        Executions of one node allowed per trial (retries excluded): a success or failure
        transition into a node already run this often ends the trial ``aborted`` instead (loops
        through successors, such as a regrasp, included).
    """

    on_fault: str = "end"
    max_attempts: int = 3
    max_retries: int | None = 100
    max_failures: int | None = 100
    max_visits: int | None = 1000

    def __post_init__(self) -> None:
        check_choice(self.on_fault, "on_fault", _FAULT_MODES, error=PlanError)
        for name, low, allow_none in (("max_attempts", 1, False), ("max_retries", 0, True),
                                      ("max_failures", 0, True), ("max_visits", 1, True)):
            value = check_int(getattr(self, name), name, low=low, allow_none=allow_none, error=PlanError)
            object.__setattr__(self, name, value)  # 3.0 (a JSON number) is stored as 3


def visit_cap_reached(trial: TrialRun, node: str) -> bool:
    """Whether moving into ``node`` (not a goal) would run it more often than ``max_visits``."""
    cap = trial.executive.failure.max_visits
    return cap is not None and trial.visits.get(node, 0) >= cap and not trial.executive.task.nodes[node].is_goal


def abort(trial: TrialRun, reason: str) -> str:
    """End the trial as an abort (a cap reached); the reason goes to the event and the log."""
    trial.result = ABORTED
    trial.reason = reason
    trial.executive.log("abort", {"node": trial.node, "reason": reason})
    return reason


def follow_fault(trial: TrialRun, ctx: ExecutionContext, node: Node, out: Fault, transitions: Transitions,
                 times: Times) -> bool:
    """Record a fault and follow it: the group's ``failure_to``, a reset, a hand-over, or the end.
    Returns whether the trial goes on."""
    executive = trial.executive
    reason = out.reason
    if executive.stopping:
        record_execution(trial, ctx, out.duration, times, FAULT, None, reason, None, None)
        trial.status = trial.result = "stopped"
        return False
    failure = executive.failure
    dest = transitions.failure_to
    if dest is None:
        how = failure.on_fault
        if how == "reset" and trial.attempt < failure.max_attempts:
            record_execution(trial, ctx, out.duration, times, FAULT, None, reason, None, None)
            trial.attempt += 1
            trial.node = executive.task.start
            executive.log("reset", {"attempt": trial.attempt, "fault_node": node.id, "reason": reason})
            return True
        if how == "operator" and MANUAL in node.modes and trial.handovers.get(node.id, 0) < failure.max_attempts:
            record_execution(trial, ctx, out.duration, times, FAULT, None, reason, None, None)
            trial.handovers[node.id] = trial.handovers.get(node.id, 0) + 1
            trial.override = MANUAL
            executive.log("handover", {"node": node.id, "count": trial.handovers[node.id], "reason": reason})
            return True
        trial.result = FAULT
    elif failure.max_failures is not None and trial.failures >= failure.max_failures:
        reason = abort(trial, f"{reason}; attempt cap: {failure.max_failures} failure transitions in this trial")
    elif visit_cap_reached(trial, dest):
        reason = abort(trial, f"{reason}; attempt cap: node {dest!r} already ran {failure.max_visits} "
                              "times in this trial")
    # the recovery: a registered recovery module's measured time, else the group's failure cost
    recovery = executive._modules.entry(node.id, RECOVERY) if executive._modules.recovers else None
    record_execution(trial, ctx, out.duration, times, FAULT, None, reason, None,
                     transitions.failure_cost if recovery is None else None)
    if recovery is None:
        trial.cost += transitions.failure_cost
    elif not _recover(trial, ctx, recovery):
        return False
    if trial.result == FAULT or trial.result == ABORTED or dest is None:
        return False
    trial.failures += 1
    trial.node = dest
    if dest == executive.task.start:
        trial.attempt += 1
    executive.log("failure-transition", {"node": node.id, "to": dest, "count": trial.failures, "reason": reason})
    return True


def _recover(trial: TrialRun, ctx: ExecutionContext, entry: ModuleEntry) -> bool:
    """Run the node's recovery module after a fault and record its ``recovery`` row; a recovery
    that faults (or raises, or times out) ends the trial with result ``fault``."""
    executive = trial.executive
    recovery_ctx = ExecutionContext(executive, trial.task, trial.trial_id, ctx.node, ctx.subtask, ctx.description,
                                    RECOVERY, ctx.group, (), trial.attempt, 0, executive.operator, executive.robot,
                                    trial.trial_index, trial.operator_id, trial.condition, ctx.visit)
    wall0, mono0 = _wall(), _mono()
    out: Any
    try:
        out = executive._caller.call(entry, recovery_ctx)
    except ModuleTimeout as exc:
        out = Fault(f"timeout after {exc.seconds:g} s")
    except Exception as exc:  # noqa: BLE001 - a failed recovery is recorded, never raised
        out = Fault(f"exception: {type(exc).__name__}: {exc}")
    times = (wall0, _wall(), mono0, _mono())
    ok = not isinstance(out, Fault)
    if not ok:
        executive.robot.hold()
        trial.result = FAULT
        trial.reason = f"recovery failed: {out.reason}"
    record_execution(trial, recovery_ctx, getattr(out, "duration", None), times, SUCCESS if ok else FAULT, None,
                     None if ok else trial.reason, None, None)
    return ok
