"""One running trial: its state and the step loop, a node visit at a time (its retries included).

At each node the policy picks the mode (it may re-plan first), the engine's rule picks the outcome
group, the module runs, and its answer moves the trial on: a success to its successor, a retry to
the same node again, a fault to :func:`vaplan.runtime._faults.follow_fault`. The rules are the
module docstring of :mod:`vaplan.runtime.executive`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

from vaplan.model import Task
from vaplan.runtime._context import ExecutionContext
from vaplan.runtime._faults import abort, follow_fault, visit_cap_reached
from vaplan.runtime._trial_rows import record_execution, record_holds
from vaplan.runtime.outcomes import RETRY_RESULT, SUCCESS, Fault, Retry, Success

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.runtime._module_calls import Times
    from vaplan.runtime._transitions import Transitions
    from vaplan.runtime.executive import Executive

__all__ = ["TrialRun"]


class TrialRun:
    """The mutable state of one running trial, and its steps."""

    __slots__ = ("executive", "control", "observers", "trial_id", "operator_id", "condition", "trial_index", "policy_name", "node", "task",
                 "transitions", "plan_text", "attempt", "visits", "failures", "handovers", "override", "cost",
                 "cursor", "n_events", "status", "result", "reason")

    def __init__(self, executive: Executive, trial_id: str, operator_id: str | None, condition: str | None,
                 trial_index: int | None) -> None:
        task, policy = executive.task, executive.policy
        self.executive = executive
        self.control = executive._control  # the executive's parts the steps use most
        self.observers = executive._observers
        self.trial_id = trial_id
        self.operator_id = operator_id
        self.condition = condition
        self.trial_index = trial_index
        self.policy_name: str = policy.name
        self.node: str = task.start
        self.task: Task = task  # the task version the policy plans on (an adaptive policy re-plans)
        self.transitions = executive._transitions.table(task)
        self.plan_text = ",".join(policy.plan)  # the plan as the rows record it
        self.attempt = 1
        self.visits: dict[str, int] = {}
        self.failures = 0
        self.handovers: dict[str, int] = {}
        self.override: str | None = None  # the mode the next execution must run in (a hand-over)
        self.cost = 0.0
        self.cursor = 0.0  # the end of the trial's timeline so far
        self.n_events = 0
        self.status = "finished"
        self.result = SUCCESS
        self.reason: str | None = None

    def _stopped(self) -> bool:
        self.status = self.result = "stopped"
        return False

    def step(self) -> bool:
        """One visit of the current node (its retries included); False once the trial has ended."""
        executive = self.executive
        node_id = self.node
        node = executive.task.nodes[node_id]
        if node.kind == "goal":
            return False
        control = self.control
        if control.polls or control.holding or control.stopping:
            control.wait(executive.operator, executive.command)
        if control.spans.pending:  # held since the last execution: hold rows at the node it delayed
            record_holds(self, node_id, node.subtask, control.spans.since_last())
        if control.stopping:
            return self._stopped()
        policy = executive.policy
        if policy.dynamic:
            policy.before_node(executive, node_id)
            self.plan_text = ",".join(policy.plan)
            self.task = cast(Task, policy.task)  # bound to a task since the executive began
            self.transitions = executive._transitions.table(self.task)
        mode = self.override or policy.modes[node_id]
        self.override = None
        tables = executive._transitions
        group = tables.group(self.task, node_id, mode, policy.plan) if tables.multi else 0
        transitions = self.transitions[(node_id, mode, group)]
        entry = executive._modules.entry(node_id, mode)
        visit = self.visits.get(node_id, 0) + 1
        self.visits[node_id] = visit
        max_retries = executive.failure.max_retries
        observers = self.observers
        retries = 0
        while True:
            ctx = ExecutionContext(executive, self.task, self.trial_id, node_id, node.subtask,
                                   executive._descriptions[node_id], mode, group, transitions.successors,
                                   self.attempt, retries, executive.operator, executive.robot, self.trial_index,
                                   self.operator_id, self.condition, visit)
            if observers.handles:
                observers.started(ctx)
            out, times = executive._caller.execute(entry, ctx, transitions)
            kind = type(out)
            if kind is Retry:
                retries += 1
                if max_retries is None or retries <= max_retries:
                    record_execution(self, ctx, out.duration, times, RETRY_RESULT, None, out.reason or None, None,
                                     None)
                    if control.stopping:
                        return self._stopped()
                    continue
                out = Fault(f"more than {max_retries} retries", out.duration)
            if kind is Success:
                return self._succeeded(ctx, out, transitions, times)
            return follow_fault(self, ctx, node, out, transitions, times)

    def _succeeded(self, ctx: ExecutionContext, out: Success, transitions: Transitions, times: Times) -> bool:
        """Record a success and move to its successor, unless that node's visit cap is reached."""
        next_node = out.to
        outcome_cost = transitions.out_cost[next_node]
        reason = None
        if visit_cap_reached(self, next_node):
            reason = abort(self, f"attempt cap: node {next_node!r} already ran "
                                 f"{self.executive.failure.max_visits} times in this trial")
        record_execution(self, ctx, out.duration, times, SUCCESS, next_node, reason, outcome_cost, None)
        self.cost += outcome_cost
        if self.control.stopping:
            return self._stopped()
        if reason is not None:
            return False
        self.node = next_node
        return True
