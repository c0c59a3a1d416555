"""The executive: runs a task the way the policy says and records every execution.

The thesis' planner "acts as a direct augmentation on an existing state machine" (Sec. 2.2): at each
node the policy says whether the robot (autonomous module) or the operator (manual module) acts,
the module reports the successor it reached, and the loop moves on until a goal. The executive owns
that loop; modules are small callables; the recorder and the operator interface attach to it.

The :class:`Executive` holds its parts, one job each: the module table (``_module_table``), calling
a module under its timeout (``_module_calls``), hold / resume / stop and the time held
(``_control``), the observers (``_observers``), the successors and costs per (node, mode, group)
(``_transitions``); a running trial is a ``_trial.TrialRun`` (the step loop), whose faults and caps
are ``_faults`` and whose recorded rows are ``_trial_rows``.

Semantics (what the expected-cost model assumes, Eq. 3.13-3.15, with failure transitions):

- A module returns a successor (success), a retry (re-run, soft error) or a fault (hard fault).
  A module exception or timeout is a fault; the robot is told to hold still first.
- A successor may be an earlier node (a loop: regrasp, re-detect); the executive simply goes there.
- Where a mode has several outcome groups (Models I/II, Sec. 3.3), the executive follows the group
  with the lowest expected cost under the current plan (the one the planner took) and records it.
- A fault in a group with ``failure_to`` pays the group's ``failure_cost`` (the recovery, e.g. back
  to the imaging pose) and continues at that node: a restart when it is the start node (Sec. 5.2's
  Models I/II resets, Model III's "transition to earlier states"; Sec. 6.2's hard-fault restart).
- A fault in a group without ``failure_to`` is terminal: with ``FailureHandling(on_fault="end")``
  (default) it ends the trial, charged the group's ``failure_cost``. ``"reset"`` restarts from the
  start node instead and ``"operator"`` hands the node to the manual module, each at most
  ``max_attempts`` times; the re-run's measured time then stands in for the failure cost.
- Caps per trial (:class:`FailureHandling`): ``max_failures`` failure transitions and
  ``max_visits`` executions of one node. Past a cap the trial ends as an abort (result
  ``"aborted"``), the reason written into the last event's ``reason`` and the runtime log.

The measured trial cost is the sum of the execution durations, the outcome costs of the successors
taken and the failure costs charged: the time to finish, restarts included, whose mean is E(start).

Time held (``hold`` to ``resume`` or ``stop``) is not module time: it is recorded as *hold rows*
(mode ``hold``, one per held span, right after the execution it interrupted or before the node it
delayed) and left out of the execution's duration when the executive measures that duration itself.
A module that reports its own ``duration`` reports module time (a paced or simulated module's clock
stops while the robot holds). Hold rows never add to the trial cost.
"""

from __future__ import annotations

import asyncio
import itertools
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from vaplan.engine import chosen_groups
from vaplan.model import RECOVERY, Task
from vaplan.runtime._context import ExecutionContext
from vaplan.runtime._control import Control
from vaplan.runtime._faults import FailureHandling
from vaplan.runtime._module_calls import ModuleCaller
from vaplan.runtime._module_table import ModuleTable
from vaplan.runtime._observers import Observers
from vaplan.runtime._transitions import TransitionTables
from vaplan.runtime._trial import TrialRun
from vaplan.runtime._trial_rows import close_trial, open_trial
from vaplan.runtime.journal import MemoryRecorder, Recorder
from vaplan.runtime.operator import OperatorInterface
from vaplan.runtime.policies import Policy
from vaplan.runtime.robot import NullRobot, Robot

__all__ = ["Executive", "ExecutionContext", "FailureHandling", "TrialResult", "choose_groups", "Module"]

Module = Callable[["ExecutionContext"], Any]


@dataclass(frozen=True)
class TrialResult:
    """One trial run by the executive.

    Attributes
    ----------
    trial_id : str
        The trial's id in the journal.
    status : str
        ``finished`` or ``stopped``.
    result : str
        ``success`` (a goal reached), ``fault`` (a terminal failure), ``aborted`` (a per-trial cap
        of :class:`FailureHandling` reached; ``reason`` says which) or ``stopped``.
    cost : float
        The measured trial cost (see the module docstring).
    node : str
        The node the trial ended at.
    n_events : int
        Events recorded.
    attempts : int
        1 + the restarts (resets and failure transitions to the start node).
    policy : str
        The policy that chose the modes.
    level : int or None
        The autonomy level, when the policy has one.
    plan : tuple of str
        The autonomous subtasks at the end of the trial.
    visits : Mapping of str to int
        Executions per node (retries excluded).
    failures : int
        The failure transitions followed.
    reason : str or None
        Why the trial aborted or faulted.
    """

    trial_id: str
    status: str
    result: str
    cost: float
    node: str  # where the trial ended (a goal on success)
    n_events: int
    attempts: int
    policy: str
    level: int | None
    plan: tuple[str, ...]
    visits: Mapping[str, int] = field(default_factory=dict)
    failures: int = 0
    reason: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON of one trial (a line of ``vaplan ros executive``; the web run page's
        result).

        Returns
        -------
        dict
            Keys ``trial_id``, ``status``, ``result``, ``cost``, ``node``, ``n_events``,
            ``attempts``, ``policy``, ``level``, ``plan``, ``visits``, ``failures`` and ``reason``.
        """
        return {"trial_id": self.trial_id, "status": self.status, "result": self.result, "cost": self.cost,
                "node": self.node, "n_events": self.n_events, "attempts": self.attempts, "policy": self.policy,
                "level": self.level, "plan": list(self.plan), "visits": dict(self.visits),
                "failures": self.failures, "reason": self.reason}



def choose_groups(task: Task, plan) -> dict[tuple[str, str], int]:
    """``(node, mode) -> group index`` the planner takes for the modes with several groups.

    The cheapest group (Models I/II, Sec. 3.3) under ``plan``: the engine's one rule,
    :func:`vaplan.engine.chosen_groups` (ties go to the first group).

    Parameters
    ----------
    task : Task
        The task.
    plan : iterable of str
        The autonomous subtasks.

    Returns
    -------
    dict of (str, str) to int
        The chosen group index per ``(node id, mode name)``.
    """
    return chosen_groups(task, plan)


class Executive:
    """Run trials of ``task`` under ``policy``, recording every module execution.

    Parameters
    ----------
    task : Task
    policy : Policy
        :class:`~vaplan.runtime.policies.FixedPlan`, ``VapThreshold``, ``VapPlus`` or ``Adaptive``.
    modules : mapping or provider, optional
        ``{(subtask_or_node, mode): callable}`` or an object with ``module_for(node, mode)``
        (e.g. :class:`vaplan.sim.SimulatedModules`); :meth:`register` adds more. Mode
        ``"recovery"`` is a recovery module (see :meth:`register`); a provider is asked for
        recovery modules only when it has ``provides_recovery = True``.
    operator : OperatorInterface, optional
    robot : Robot, optional
        Told to ``hold()`` on hold, stop, exception and timeout, before anything else.
    recorder : Recorder, optional
        Default a :class:`~vaplan.runtime.journal.MemoryRecorder` (``executive.recorder``).
    failure : FailureHandling, optional
    timeout : float, optional
        Default per-execution timeout in seconds (``None``: none).

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.runtime import Executive, FixedPlan, Success
    >>> t = vaplan.loads_task('''
    ... name: toy
    ... start: a
    ... subtasks: {P1: pick}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {cost: 2, next: [{to: g, p: 0.9}], failure_cost: 10},
    ...       manual: {cost: 5, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> ex = Executive(t, FixedPlan(["P1"]))
    >>> _ = ex.register("P1", autonomous=lambda ctx: Success("g", duration=2.0))
    >>> r = ex.run_trial()
    >>> (r.result, r.cost)
    ('success', 2.0)
    """


    def __init__(self, task: Task, policy: Policy, *, modules: Any = None, operator: OperatorInterface | None = None,
                 robot: Robot | None = None, recorder: Recorder | None = None,
                 failure: FailureHandling | None = None, timeout: float | None = None) -> None:
        self.task = task
        self.policy = policy
        self.operator = operator if operator is not None else OperatorInterface()
        self.robot = robot if robot is not None else NullRobot()
        self.recorder = recorder if recorder is not None else MemoryRecorder()
        self.failure = failure if failure is not None else FailureHandling()
        self.timeout = timeout
        self.trial_id: str | None = None
        self._modules = ModuleTable(task, modules)
        self._caller = ModuleCaller(self)
        self._control = Control(self.operator)
        self._observers = Observers(self.log)
        self._transitions = TransitionTables(task)
        self._ids = (uuid.uuid4().hex[:12], itertools.count(1))
        self._descriptions = {node_id: task.subtasks.get(node.subtask) if node.subtask else None
                              for node_id, node in task.nodes.items()}
        self.operator.attach(self.command)
        policy.bind(task)

    @property
    def provider(self) -> Any:
        """The module provider given as ``modules`` (an object with ``module_for``), or ``None``."""
        return self._modules.provider

    # -- observers -----------------------------------------------------------------------------
    def add_observer(self, observer: Any = None, *, module_started: Callable[[ExecutionContext], Any] | None = None,
                     module_finished: Callable[[ExecutionContext, Mapping[str, Any]], Any] | None = None) -> Any:
        """Watch every module execution (a py_trees-visitor-style hook: status displays, mode
        indicators, loggers), without wrapping the modules.

        ``observer`` is any object with a ``module_started(ctx)`` and/or a
        ``module_finished(ctx, event)`` method, or pass the callbacks as keywords. ``module_started``
        runs in the executive's thread just before the module is called (after the policy chose
        the mode; ``ctx.mode`` says AUTONOMOUS or MANUAL; once per retry, ``ctx.retry`` counts);
        ``module_finished`` right after the execution's event was recorded (``event`` is the
        recorded row: ``result``, ``next_node``, ``reason``, times). An observer's exception is
        logged (kind ``observer-error``) and never stops the trial. Returns a handle for
        :meth:`remove_observer`.
        """
        return self._observers.add(observer, module_started, module_finished)

    def remove_observer(self, handle: Any) -> None:
        """Stop calling an observer (the handle :meth:`add_observer` returned, or the object)."""
        self._observers.remove(handle)

    # -- registration --------------------------------------------------------------------------
    def register(self, key: str, *, autonomous: Module | None = None, manual: Module | None = None,
                 fixed: Module | None = None, recovery: Module | None = None,
                 timeout: float | None = None, **modes: Module) -> Executive:
        """Register the implementations of a subtask (all its nodes) or of one node (overrides).

        A task with modes of its own takes its other modes by name (``assisted=...``).

        ``recovery`` runs after a fault the task charges a failure cost for (a failure transition or
        a terminal failure), e.g. returning the arm to the imaging pose: its measured time (or the
        ``duration`` it reports) is recorded as a ``recovery`` row and charged instead of the group's
        ``failure_cost``; a recovery returning :class:`Fault` or raising ends the trial.
        """
        self._modules.register(key, {"autonomous": autonomous, "manual": manual, "fixed": fixed,
                                     RECOVERY: recovery}, timeout, named=modes)
        return self

    # -- control (thread-safe) -----------------------------------------------------------------
    def command(self, word: str, *, reason: str | None = None) -> None:
        """``hold`` / ``resume`` / ``stop`` from any thread; hold and stop tell the robot first.

        A hold lasts until ``resume`` or ``stop``; its span is recorded as hold rows (``reason``,
        e.g. ``"console disconnected"``, goes into their ``reason``), never as module time."""
        self._control.apply(word, reason, self.robot)
        self.log(word, {"reason": reason} if reason else {})

    @property
    def holding(self) -> bool:
        """Whether a ``hold`` is in force (until ``resume`` or ``stop``)."""
        return self._control.holding and not self._control.stopping

    @property
    def stopping(self) -> bool:
        """Whether a ``stop`` is in force for the current trial (a long-running module should end)."""
        return self._control.stopping

    def hold(self) -> None:
        self.command("hold")

    def resume(self) -> None:
        self.command("resume")

    def stop(self) -> None:
        self.command("stop")

    def log(self, kind: str, payload: Mapping[str, Any]) -> None:
        """Write a runtime log entry (level changes, proposals, hold/resume/stop) for the current trial."""
        self.recorder.log(self.trial_id, kind, payload, wall=time.time(), mono=time.monotonic())

    def close(self) -> None:
        self._caller.close()

    # -- the loop ------------------------------------------------------------------------------
    def run_trial(self, *, trial_id: str | None = None, operator_id: str | None = None,
                  condition: str | None = None, trial_index: int | None = None) -> TrialResult:
        """Run one trial from the start node to a goal, a terminal fault, an abort (a cap) or a stop."""
        trial = self._begin(trial_id, operator_id, condition, trial_index)
        while trial.step():
            pass
        return self._finish(trial)

    def _begin(self, trial_id: str | None, operator_id: str | None, condition: str | None,
               trial_index: int | None) -> TrialRun:
        """Open the trial: its id, the policy's start, the recorder's trial row."""
        if trial_id is None:
            trial_id = f"{self._ids[0]}-{next(self._ids[1])}"
        self.trial_id = trial_id
        self._control.stopping = False
        self.policy.start_trial(self)
        trial = TrialRun(self, trial_id, operator_id, condition, trial_index)
        open_trial(trial)
        return trial

    def _finish(self, trial: TrialRun) -> TrialResult:
        """Close the trial row and return its result."""
        close_trial(trial)
        self.trial_id = None
        policy = self.policy
        return TrialResult(trial.trial_id, trial.status, trial.result, trial.cost, trial.node, trial.n_events,
                           trial.attempt, policy.name, policy.level, tuple(policy.plan), trial.visits,
                           trial.failures, trial.reason)

    async def arun_trial(self, **kwargs) -> TrialResult:
        """:meth:`run_trial` from inside a running event loop (runs in a worker thread)."""
        return await asyncio.to_thread(self.run_trial, **kwargs)
