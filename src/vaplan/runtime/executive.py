"""The executive: runs a task the way the policy says and records every execution.

The thesis' planner "acts as a direct augmentation on an existing state machine" (Sec. 2.2): at each
node the policy says whether the robot (autonomous module) or the operator (manual module) acts,
the module reports the successor it reached, and the loop moves on until a goal. The executive owns
that loop; modules are small callables; the recorder and the operator interface attach to it.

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
import inspect
import itertools
import math
import threading
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from vaplan._checks import check_int
from vaplan.engine import chosen_groups
from vaplan.errors import PlanError
from vaplan.model import HOLD, MANUAL, RECOVERY, Task
from vaplan.runtime.journal import MemoryRecorder, Recorder
from vaplan.runtime.operator import OperatorInterface
from vaplan.runtime.outcomes import ABORTED, FAULT, RETRY_RESULT, SUCCESS, Fault, Retry, Success
from vaplan.runtime.policies import Policy
from vaplan.runtime.robot import NullRobot, Robot

__all__ = ["Executive", "ExecutionContext", "FailureHandling", "TrialResult", "choose_groups", "Module"]

Module = Callable[["ExecutionContext"], Any]

_FAULT_MODES = ("end", "reset", "operator")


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
        if self.on_fault not in _FAULT_MODES:
            raise PlanError(f"on_fault must be one of {', '.join(_FAULT_MODES)}, got {self.on_fault!r}")
        for name, low, allow_none in (("max_attempts", 1, False), ("max_retries", 0, True),
                                      ("max_failures", 0, True), ("max_visits", 1, True)):
            value = check_int(getattr(self, name), name, low=low, allow_none=allow_none, error=PlanError)
            object.__setattr__(self, name, value)  # 3.0 (a JSON number) is stored as 3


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


class ExecutionContext:
    """What a module sees: where it runs, which outcome group it follows, and the interfaces.

    ``successors`` are the nodes the module may report (the outcomes of the followed group);
    ``attempt`` is 1 + the trial's restarts so far; ``visit`` counts this node's executions in the
    trial (1 on the first; a loop or a failure transition back here makes it 2, ...); ``retry``
    counts the retries of this execution; ``features`` is a dict the module may fill with sensor
    readings (recorded as JSON).
    """

    __slots__ = ("executive", "task", "trial_id", "node", "subtask", "description", "mode", "group",
                 "successors", "attempt", "retry", "operator", "robot", "features", "trial_index",
                 "operator_id", "condition", "visit")

    def __init__(self, executive, task, trial_id, node, subtask, description, mode, group, successors,
                 attempt, retry, operator, robot, trial_index, operator_id, condition, visit=1):
        self.executive = executive
        self.task = task
        self.trial_id = trial_id
        self.node = node
        self.subtask = subtask
        self.description = description
        self.mode = mode
        self.group = group
        self.successors = successors
        self.attempt = attempt
        self.retry = retry
        self.operator = operator
        self.robot = robot
        self.features: dict[str, Any] = {}
        self.trial_index = trial_index
        self.operator_id = operator_id
        self.condition = condition
        self.visit = visit

    def __repr__(self) -> str:
        return (f"ExecutionContext(node={self.node!r}, subtask={self.subtask!r}, mode={self.mode!r}, "
                f"group={self.group}, visit={self.visit})")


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


_PLAIN = frozenset((str, Success, Retry, Fault))
_wall = time.time
_mono = time.monotonic


class _Row:
    """What the loop needs of one (node, mode, group): successors, their costs, the failure path."""

    __slots__ = ("successors", "out_cost", "failure_cost", "failure_to")

    def __init__(self, successors, out_cost, failure_cost, failure_to):
        self.successors = successors
        self.out_cost = out_cost
        self.failure_cost = failure_cost
        self.failure_to = failure_to


class _TrialState:
    """The mutable state of one running trial."""

    __slots__ = ("policy_name", "tid", "operator_id", "condition", "trial_index", "node", "task", "table", "plan_s", "attempt",
                 "visits", "failures", "handovers", "override", "cost", "cursor", "n_events", "status", "result",
                 "reason")

    policy_name: str  # set by _begin, once the policy has started the trial

    def __init__(self, tid, operator_id, condition, trial_index, node, task, table, plan_s):
        self.tid = tid
        self.operator_id = operator_id
        self.condition = condition
        self.trial_index = trial_index
        self.node = node
        self.task = task
        self.table = table
        self.plan_s = plan_s
        self.attempt = 1
        self.visits: dict[str, int] = {}
        self.failures = 0
        self.handovers: dict[str, int] = {}
        self.override: str | None = None
        self.cost = 0.0
        self.cursor = 0.0
        self.n_events = 0
        self.status = "finished"
        self.result = SUCCESS
        self.reason: str | None = None


class _Holds:
    """The executive's held spans, taken window by window in time order: each execution takes the
    held time inside it, each step first takes what was held since the last window, so every held
    second is recorded once. Thread-safe: ``begin`` / ``end`` come from any thread, ``take`` from
    the executive's."""

    __slots__ = ("_lock", "_open", "_closed", "_mark", "pending")

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._open: tuple[float, float, str | None] | None = None  # (mono, wall, reason)
        self._closed: list[tuple[float, float, float, str | None]] = []  # (mono0, mono1, wall0, reason)
        self._mark = -math.inf  # the end of the last window taken
        self.pending = False  # a span is open or not yet taken (a plain flag, read without the lock)

    def begin(self, reason: str | None) -> None:
        with self._lock:
            if self._open is None:
                self._open = (_mono(), _wall(), reason)
                self.pending = True

    def end(self) -> None:
        with self._lock:
            if self._open is not None:
                m0, w0, why = self._open
                self._closed.append((m0, _mono(), w0, why))
                self._open = None

    def take(self, a: float, b: float) -> list[tuple[float, float, float, float, str | None]]:
        """The held pieces inside the monotonic window ``[a, b]`` not taken before: ``(mono0, mono1,
        wall0, wall1, reason)`` (an open span counts up to ``b``)."""
        with self._lock:
            a = max(a, self._mark)
            self._mark = max(self._mark, b)
            spans = list(self._closed)
            if self._open is not None:
                m0, w0, why = self._open
                spans.append((m0, b, w0, why))
            out = []
            for m0, m1, w0, why in spans:
                lo, hi = max(a, m0), min(b, m1)
                if hi > lo:
                    out.append((lo, hi, w0 + (lo - m0), w0 + (hi - m0), why))
            self._closed = [sp for sp in self._closed if sp[1] > b]
            self.pending = self._open is not None or bool(self._closed)
            return out


class _Entry:
    __slots__ = ("fn", "is_async", "timeout", "fast")

    def __init__(self, fn, timeout):
        self.fn = fn
        self.is_async = inspect.iscoroutinefunction(fn) or inspect.iscoroutinefunction(type(fn).__call__)
        self.timeout = timeout
        self.fast = not self.is_async and timeout is None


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
        self._provider = modules if modules is not None and hasattr(modules, "module_for") else None
        # a provider's recovery modules only when it says it has them (others answer every mode)
        self._provider_recovers = bool(getattr(self._provider, "provides_recovery", False))
        self._recovers = self._provider_recovers
        self._registered: dict[tuple[str, str], _Entry] = {}
        if modules is not None and self._provider is None:
            for (key, mode), fn in dict(modules).items():
                self._add(key, mode, fn, None)
                self._recovers |= mode == RECOVERY
        self._resolved: dict[tuple[str, str], _Entry | None] = {}
        self._tables: dict[int, tuple[dict, Task]] = {}
        self._groups_cache: dict[tuple[int, tuple[str, ...]], dict] = {}
        self._multi = any(len(md.groups) > 1 for n in task.nodes.values() for md in n.modes.values())
        self._loop: asyncio.AbstractEventLoop | None = None
        self._holding = False  # plain flags: set from any thread, read every step (cheap)
        self._stopping = False
        self._holds = _Holds()
        self._ids = (uuid.uuid4().hex[:12], itertools.count(1))
        self._polls = type(self.operator).poll is not OperatorInterface.poll
        self.trial_id: str | None = None
        self._nodes = task.nodes
        self._desc = {nid: task.subtasks.get(n.subtask) if n.subtask else None for nid, n in task.nodes.items()}
        self._observers: list[tuple[Any, Any, Any]] = []
        self.operator.attach(self.command)
        policy.bind(task)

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
        start = module_started if module_started is not None else getattr(observer, "module_started", None)
        finish = module_finished if module_finished is not None else getattr(observer, "module_finished", None)
        if start is None and finish is None:
            raise PlanError("an observer needs module_started and/or module_finished")
        handle = (observer, start, finish)
        self._observers = [*self._observers, handle]  # copy on write: safe while a trial runs
        return handle

    def remove_observer(self, handle: Any) -> None:
        """Stop calling an observer (the handle :meth:`add_observer` returned, or the object)."""
        self._observers = [h for h in self._observers if h is not handle and h[0] is not handle]

    def _notify(self, which: int, *args: Any) -> None:
        for h in self._observers:
            fn = h[which]
            if fn is not None:
                try:
                    fn(*args)
                except Exception as exc:  # noqa: BLE001 - a display must never stop the robot's trial
                    self.log("observer-error", {"error": f"{type(exc).__name__}: {exc}"})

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
        if key not in self.task.subtasks and key not in self.task.nodes:
            raise PlanError(f"{key!r} is neither a subtask nor a node of {self.task.name!r}")
        for mode in modes:
            if mode not in self.task.modes:
                from vaplan._checks import did_you_mean

                raise PlanError(f"{mode!r} is not a mode of {self.task.name!r}{did_you_mean(mode, self.task.modes)}")
        for mode, fn in (("autonomous", autonomous), ("manual", manual), ("fixed", fixed), (RECOVERY, recovery),
                         *modes.items()):
            if fn is not None:
                self._add(key, mode, fn, timeout)
        if recovery is not None:
            self._recovers = True
        self._resolved.clear()
        return self

    def _add(self, key, mode, fn, timeout):
        if not callable(fn):
            raise PlanError(f"the {mode} module of {key!r} must be callable, got {type(fn).__name__}")
        self._registered[(key, mode)] = _Entry(fn, timeout)

    def _entry(self, node: str, mode: str) -> _Entry | None:
        k = (node, mode)
        try:
            return self._resolved[k]
        except KeyError:
            pass
        e = self._registered.get(k)
        if e is None:
            sub = self.task.nodes[node].subtask
            e = self._registered.get((sub, mode)) if sub is not None else None
        if e is None and self._provider is not None and (mode != RECOVERY or self._provider_recovers):
            fn = self._provider.module_for(node, mode)
            e = _Entry(fn, None) if fn is not None else None
        self._resolved[k] = e
        return e

    # -- control (thread-safe) -----------------------------------------------------------------
    def command(self, word: str, *, reason: str | None = None) -> None:
        """``hold`` / ``resume`` / ``stop`` from any thread; hold and stop tell the robot first.

        A hold lasts until ``resume`` or ``stop``; its span is recorded as hold rows (``reason``,
        e.g. ``"console disconnected"``, goes into their ``reason``), never as module time."""
        if word == "hold":
            self.robot.hold()
            self._holding = True
            self._holds.begin(reason)
        elif word == "stop":
            self.robot.hold()
            self._stopping = True
            self._holds.end()
        elif word == "resume":
            self._holds.end()
            self._holding = False
            resume = getattr(self.robot, "resume", None)
            if resume is not None:
                resume()
        else:
            raise PlanError(f"unknown command {word!r}; use hold, resume or stop")
        self.log(word, {"reason": reason} if reason else {})

    @property
    def holding(self) -> bool:
        """Whether a ``hold`` is in force (until ``resume`` or ``stop``)."""
        return self._holding and not self._stopping

    def hold(self) -> None:
        self.command("hold")

    def resume(self) -> None:
        self.command("resume")

    def stop(self) -> None:
        self.command("stop")

    def log(self, kind: str, payload: Mapping[str, Any]) -> None:
        """Write a runtime log entry (level changes, proposals, hold/resume/stop) for the current trial."""
        self.recorder.log(self.trial_id, kind, payload, wall=time.time(), mono=time.monotonic())

    def _control(self) -> None:
        if self._polls:
            cmd = self.operator.poll()
            if cmd:
                self.command(cmd)
        while self._holding and not self._stopping:
            cmd = self.operator.wait_command(0.05)
            if cmd:
                self.command(cmd)

    # -- tables --------------------------------------------------------------------------------
    def _table(self, task: Task) -> dict:
        """(node, mode, group) -> :class:`_Row`, per task version."""
        key = id(task)
        cached = self._tables.get(key)
        if cached is not None:
            return cached[0]
        t: dict = {}
        for nid, n in task.nodes.items():
            for m, md in n.modes.items():
                for gi, g in enumerate(md.groups):
                    t[(nid, m, gi)] = _Row(tuple(o.to for o in g.outcomes), {o.to: o.cost for o in g.outcomes},
                                           g.failure_cost, g.failure_to)
        if len(self._tables) > 64:
            self._tables.clear()
        self._tables[key] = (t, task)  # keep the task alive so id() stays unique
        return t

    def _group(self, task: Task, node: str, mode: str) -> int:
        if not self._multi:
            return 0
        key = (id(task), self.policy.plan)
        g = self._groups_cache.get(key)
        if g is None:
            if len(self._groups_cache) > 64:
                self._groups_cache.clear()
            g = self._groups_cache[key] = choose_groups(task, self.policy.plan)
        return g.get((node, mode), 0)

    # -- calling modules -----------------------------------------------------------------------
    def _call(self, entry: _Entry, ctx: ExecutionContext) -> Any:
        timeout = entry.timeout if entry.timeout is not None else self.timeout
        if entry.is_async:
            return self._run_async(entry.fn(ctx), timeout)
        if timeout is None:
            out = entry.fn(ctx)
        else:
            out = self._call_thread(entry.fn, ctx, timeout)
        return self._resolve(out, entry, timeout)

    def _resolve(self, out, entry, timeout):
        if inspect.isawaitable(out):
            return self._run_async(out, entry.timeout if entry.timeout is not None else timeout)
        return out

    def _call_thread(self, fn, ctx, timeout):
        box: list = []

        def target():
            try:
                box.append((True, fn(ctx)))
            except BaseException as exc:  # noqa: BLE001 - reported as a fault
                box.append((False, exc))

        th = threading.Thread(target=target, name=f"vaplan-module-{ctx.node}", daemon=True)
        th.start()
        th.join(timeout)
        if not box:
            raise _Timeout(timeout)
        ok, val = box[0]
        if not ok:
            raise val
        return val

    def _run_async(self, awaitable, timeout):
        if self._loop is None or self._loop.is_closed():
            self._loop = asyncio.new_event_loop()
        return self._loop.run_until_complete(self._await(awaitable, timeout))

    async def _await(self, awaitable, timeout):
        task = asyncio.ensure_future(awaitable)
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            wait = 0.02 if deadline is None else max(0.0, min(0.02, deadline - time.monotonic()))
            done, _ = await asyncio.wait({task}, timeout=wait)
            if done:
                return task.result()
            if self._stopping:
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
                return Fault("stopped by operator")
            if deadline is not None and time.monotonic() >= deadline:
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
                raise _Timeout(timeout)

    def close(self) -> None:
        if self._loop is not None and not self._loop.is_closed():
            self._loop.close()

    # -- the loop ------------------------------------------------------------------------------
    def run_trial(self, *, trial_id: str | None = None, operator_id: str | None = None,
                  condition: str | None = None, trial_index: int | None = None) -> TrialResult:
        """Run one trial from the start node to a goal, a terminal fault, an abort (a cap) or a stop."""
        st = self._begin(trial_id, operator_id, condition, trial_index)
        while self._step(st):
            pass
        return self._finish(st)

    def _begin(self, trial_id, operator_id, condition, trial_index) -> _TrialState:
        """Open the trial: its id, the policy's start, the recorder's trial row."""
        task, policy = self.task, self.policy
        tid = trial_id if trial_id is not None else f"{self._ids[0]}-{next(self._ids[1])}"
        self.trial_id = tid
        self._stopping = False
        policy.start_trial(self)
        st = _TrialState(tid, operator_id, condition, trial_index, task.start, task, self._table(task),
                         ",".join(policy.plan))
        st.policy_name = policy.name
        st.cursor = wall0 = time.time()
        bind = getattr(self.recorder, "bind_task", None)
        if bind is not None:
            bind(tid, task)
        self.recorder.begin_trial({"trial_id": tid, "task": task.name, "policy": policy.name, "level": policy.level,
                                   "plan": st.plan_s, "operator": operator_id, "condition": condition,
                                   "trial_index": trial_index, "wall_start": wall0, "mono_start": time.monotonic()})
        return st

    def _finish(self, st: _TrialState) -> TrialResult:
        """Close the trial row and return its result."""
        policy = self.policy
        # the trial row ends with the level and plan the trial finished under (A_L may change
        # between subtasks); every event keeps the level and plan it ran under
        self.recorder.end_trial(st.tid, status=st.status, result=st.result, cost=st.cost, wall_end=time.time(),
                                mono_end=time.monotonic(), n_events=st.n_events, level=policy.level,
                                plan=",".join(policy.plan))
        self.trial_id = None
        return TrialResult(st.tid, st.status, st.result, st.cost, st.node, st.n_events, st.attempt, policy.name,
                           policy.level, tuple(policy.plan), st.visits, st.failures, st.reason)

    def _step(self, st: _TrialState) -> bool:
        """One visit of the current node (its retries included); False once the trial has ended."""
        node = st.node
        n = self._nodes[node]
        if n.kind == "goal":
            return False
        if self._polls or self._holding or self._stopping:
            self._control()
        if self._holds.pending:  # held since the last execution: hold rows at the node it delayed
            self._record_holds(st, node, n.subtask, self._holds.take(-math.inf, _mono()))
        if self._stopping:
            st.status = st.result = "stopped"
            return False
        policy = self.policy
        if policy.dynamic:
            policy.before_node(self, node)
            st.plan_s = ",".join(policy.plan)
            st.task = policy.task
            st.table = self._table(st.task)
        mode = st.override or policy.modes[node]
        st.override = None
        gi = self._group(st.task, node, mode) if self._multi else 0
        row = st.table[(node, mode, gi)]
        entry = self._entry(node, mode)
        visit = st.visits.get(node, 0) + 1
        st.visits[node] = visit
        max_retries = self.failure.max_retries
        retries = 0
        while True:
            ctx = ExecutionContext(self, st.task, st.tid, node, n.subtask, self._desc[node], mode, gi, row.successors,
                                   st.attempt, retries, self.operator, self.robot, st.trial_index, st.operator_id,
                                   st.condition, visit)
            if self._observers:
                self._notify(1, ctx)
            out, times = self._execute(entry, ctx, row)
            tp = type(out)
            if tp is Retry:
                retries += 1
                if max_retries is None or retries <= max_retries:
                    self._record(st, ctx, out.duration, times, RETRY_RESULT, None, out.reason or None, None, None)
                    if self._stopping:
                        st.status = st.result = "stopped"
                        return False
                    continue
                out = Fault(f"more than {max_retries} retries", out.duration)
            if tp is Success:
                return self._succeeded(st, ctx, out, row, times)
            return self._faulted(st, ctx, n, out, row, times)

    def _execute(self, entry: _Entry | None, ctx: ExecutionContext, row: _Row) -> tuple[Any, tuple]:
        """Call the module; every answer becomes a Success, Retry or Fault (the robot told to hold on
        anything that is not a clean answer). Returns it with (wall0, wall1, mono0, mono1)."""
        w0 = _wall()
        m0 = _mono()
        robot = self.robot
        out: Any  # the module's answer: a Success, Retry or Fault, or a bare successor id
        if entry is None:
            robot.hold()
            out = Fault(f"no {ctx.mode} module registered for node {ctx.node!r}")
        else:
            timeout = self.timeout
            try:
                if entry.fast and timeout is None:
                    out = entry.fn(ctx)
                    if type(out) not in _PLAIN:
                        out = self._resolve(out, entry, timeout)
                else:
                    out = self._call(entry, ctx)
            except _Timeout as exc:
                robot.hold()
                out = Fault(f"timeout after {exc.seconds:g} s")
            except Exception as exc:  # noqa: BLE001 - a module exception is a recorded fault
                robot.hold()
                out = Fault(f"exception: {type(exc).__name__}: {exc}")
        times = (w0, _wall(), m0, _mono())
        tp = type(out)
        if tp is str:
            out = Success(out)
            tp = Success
        if tp is Success:
            if out.to not in row.out_cost:
                robot.hold()
                out = Fault(f"module returned {out.to!r}, not a successor of {ctx.node!r} "
                            f"(expected one of {', '.join(row.successors)})", out.duration)
        elif tp is not Retry and tp is not Fault:
            robot.hold()
            out = Fault(f"module returned {type(out).__name__}, not a successor, Retry or Fault")
        return out, times

    def _succeeded(self, st: _TrialState, ctx: ExecutionContext, out: Success, row: _Row, times) -> bool:
        """Record a success and move to its successor, unless that node's visit cap is reached."""
        nxt = out.to
        oc = row.out_cost[nxt]
        reason = None
        cap = self.failure.max_visits
        if cap is not None and st.visits.get(nxt, 0) >= cap and not self.task.nodes[nxt].is_goal:
            reason = self._abort(st, f"attempt cap: node {nxt!r} already ran {cap} times in this trial")
        self._record(st, ctx, out.duration, times, SUCCESS, nxt, reason, oc, None)
        st.cost += oc
        if self._stopping:
            st.status = st.result = "stopped"
            return False
        if reason is not None:
            return False
        st.node = nxt
        return True

    def _faulted(self, st: _TrialState, ctx: ExecutionContext, n, out: Fault, row: _Row, times) -> bool:
        """Record a fault and follow it: the group's ``failure_to``, a reset, a hand-over, or the end."""
        reason = out.reason
        if self._stopping:
            self._record(st, ctx, out.duration, times, FAULT, None, reason, None, None)
            st.status = st.result = "stopped"
            return False
        failure = self.failure
        node = n.id
        dest = row.failure_to
        if dest is None:
            how = failure.on_fault
            if how == "reset" and st.attempt < failure.max_attempts:
                self._record(st, ctx, out.duration, times, FAULT, None, reason, None, None)
                st.attempt += 1
                st.node = self.task.start
                self.log("reset", {"attempt": st.attempt, "fault_node": node, "reason": reason})
                return True
            if how == "operator" and MANUAL in n.modes and st.handovers.get(node, 0) < failure.max_attempts:
                self._record(st, ctx, out.duration, times, FAULT, None, reason, None, None)
                st.handovers[node] = st.handovers.get(node, 0) + 1
                st.override = MANUAL
                self.log("handover", {"node": node, "count": st.handovers[node], "reason": reason})
                return True
            st.result = FAULT
        elif failure.max_failures is not None and st.failures >= failure.max_failures:
            reason = self._abort(st, f"{reason}; attempt cap: {failure.max_failures} failure transitions in this trial")
        elif (failure.max_visits is not None and st.visits.get(dest, 0) >= failure.max_visits
              and not self.task.nodes[dest].is_goal):
            reason = self._abort(st, f"{reason}; attempt cap: node {dest!r} already ran {failure.max_visits} "
                                     "times in this trial")
        # the recovery: a registered recovery module's measured time, else the group's failure cost
        recovery = self._entry(node, RECOVERY) if self._recovers else None
        self._record(st, ctx, out.duration, times, FAULT, None, reason, None,
                     row.failure_cost if recovery is None else None)
        if recovery is None:
            st.cost += row.failure_cost
        elif not self._recover(st, ctx, recovery):
            return False
        if st.result == FAULT or st.result == ABORTED:
            return False
        st.failures += 1
        st.node = dest
        if dest == self.task.start:
            st.attempt += 1
        self.log("failure-transition", {"node": node, "to": dest, "count": st.failures, "reason": reason})
        return True

    def _recover(self, st: _TrialState, ctx: ExecutionContext, entry: _Entry) -> bool:
        """Run the node's recovery module after a fault and record its ``recovery`` row; a recovery
        that faults (or raises, or times out) ends the trial with result ``fault``."""
        rctx = ExecutionContext(self, st.task, st.tid, ctx.node, ctx.subtask, ctx.description, RECOVERY, ctx.group,
                                (), st.attempt, 0, self.operator, self.robot, st.trial_index, st.operator_id,
                                st.condition, ctx.visit)
        w0, m0 = _wall(), _mono()
        try:
            out = self._call(entry, rctx)
        except _Timeout as exc:
            out = Fault(f"timeout after {exc.seconds:g} s")
        except Exception as exc:  # noqa: BLE001 - a failed recovery is recorded, never raised
            out = Fault(f"exception: {type(exc).__name__}: {exc}")
        times = (w0, _wall(), m0, _mono())
        ok = not isinstance(out, Fault)
        if not ok:
            self.robot.hold()
            st.result = FAULT
            st.reason = f"recovery failed: {out.reason}"
        self._record(st, rctx, getattr(out, "duration", None), times, SUCCESS if ok else FAULT, None,
                     None if ok else st.reason, None, None)
        return ok

    def _abort(self, st: _TrialState, reason: str) -> str:
        """End the trial as an abort (a cap reached); the reason goes to the event and the log."""
        st.result = ABORTED
        st.reason = reason
        self.log("abort", {"node": st.node, "reason": reason})
        return reason

    def _record(self, st: _TrialState, ctx: ExecutionContext, duration, times, res, nxt, reason, oc, fc) -> None:
        """Write one execution's event (on the trial's timeline) and tell the observers; the time
        held during it follows as hold rows, outside the execution's measured duration."""
        w0, w1, m0, m1 = times
        held = self._holds.take(m0, m1) if self._holds.pending else ()
        if duration is not None:
            dur = duration
        else:
            dur = max(0.0, m1 - m0 - sum(p[1] - p[0] for p in held))
        start = st.cursor
        st.cursor = end = start + dur
        st.cost += dur
        policy = self.policy
        event = {
            "trial_id": st.tid, "operator": st.operator_id, "condition": st.condition,
            "trial_index": st.trial_index, "node": ctx.node, "subtask": ctx.subtask, "mode": ctx.mode,
            "start": start, "end": end, "result": res, "next_node": nxt, "level": policy.level, "plan": st.plan_s,
            "features": ctx.features or None, "policy": st.policy_name, "attempt": st.attempt,
            "group_index": ctx.group, "reason": reason, "wall_start": w0, "wall_end": w1, "mono_start": m0,
            "mono_end": m1, "outcome_cost": oc, "failure_cost": fc,
        }
        self.recorder.add_event(event)
        st.n_events += 1
        if held:
            self._record_holds(st, ctx.node, ctx.subtask, held)
        if self._observers:
            self._notify(2, ctx, event)

    def _record_holds(self, st: _TrialState, node: str, subtask: str | None, pieces) -> None:
        """Write a hold row per held piece on the trial's timeline (never charged to the cost)."""
        policy = self.policy
        for m0, m1, w0, w1, why in pieces:
            start = st.cursor
            st.cursor = end = start + (m1 - m0)
            self.recorder.add_event({
                "trial_id": st.tid, "operator": st.operator_id, "condition": st.condition,
                "trial_index": st.trial_index, "node": node, "subtask": subtask, "mode": HOLD,
                "start": start, "end": end, "result": SUCCESS, "next_node": None, "level": policy.level,
                "plan": st.plan_s, "features": None, "policy": st.policy_name, "attempt": st.attempt,
                "group_index": None, "reason": why, "wall_start": w0, "wall_end": w1, "mono_start": m0,
                "mono_end": m1, "outcome_cost": None, "failure_cost": None,
            })
            st.n_events += 1

    async def arun_trial(self, **kwargs) -> TrialResult:
        """:meth:`run_trial` from inside a running event loop (runs in a worker thread)."""
        return await asyncio.to_thread(self.run_trial, **kwargs)


class _Timeout(Exception):
    def __init__(self, seconds: float) -> None:
        super().__init__(seconds)
        self.seconds = seconds
