"""The executive: runs a task the way the policy says and records every execution (issue 5).

The thesis' planner "acts as a direct augmentation on an existing state machine" (Sec. 2.2): at each
node the policy says whether the robot (autonomous module) or the operator (manual module) acts,
the module reports the successor it reached, and the loop moves on until a goal. The executive owns
that loop; modules are small callables; the recorder and the operator interface attach to it.

Semantics (what the expected-cost model assumes, Eq. 3.13-3.15):

- A module returns a successor (success), a retry (re-run, soft error) or a fault (hard fault).
  A module exception or timeout is a fault; the robot is told to hold still first.
- Where a mode has several outcome groups (Models I/II, Sec. 3.3), the executive follows the group
  with the lowest expected cost under the current plan (the one the planner took) and records it.
- With ``FailureHandling(on_fault="end")`` (default) a fault ends the trial and the group's
  ``failure_cost`` is charged: the measured trial cost is the sum of the execution durations, the
  outcome costs of the successors taken and that failure cost -- the quantity whose mean is E(start).
  ``"reset"`` restarts from the start node (as the thesis' experiments did, Sec. 6.2) and
  ``"operator"`` hands the node to the manual module, each at most ``max_attempts`` times; the
  re-run's measured time then stands in for the failure cost.
"""

from __future__ import annotations

import asyncio
import inspect
import itertools
import threading
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from vaplan.engine import expected_cost
from vaplan.errors import PlanError
from vaplan.model import MANUAL, Task
from vaplan.runtime.operator import OperatorInterface
from vaplan.runtime.outcomes import FAULT, RETRY_RESULT, SUCCESS, Fault, Retry, Success
from vaplan.runtime.policies import Policy
from vaplan.runtime.robot import NullRobot, Robot
from vaplan.runtime.journal import MemoryRecorder, Recorder

__all__ = ["Executive", "ExecutionContext", "FailureHandling", "TrialResult", "choose_groups", "Module"]

Module = Callable[["ExecutionContext"], Any]

_FAULT_MODES = ("end", "reset", "operator")


@dataclass(frozen=True)
class FailureHandling:
    """What a hard fault does.

    Parameters
    ----------
    on_fault : {"end", "reset", "operator"}
        ``end`` (default): the trial ends, charged the failure cost. ``reset``: start again from the
        start node (a new attempt of the same trial). ``operator``: re-run the node with its manual
        module (the operator takes over).
    max_attempts : int
        Cap on resets per trial (``reset``) or hand-overs per node (``operator``); past it the fault
        ends the trial.
    max_retries : int or None
        Retries allowed for one execution before the next retry counts as a fault (``None``: no cap).
    """

    on_fault: str = "end"
    max_attempts: int = 3
    max_retries: int | None = 100

    def __post_init__(self) -> None:
        if self.on_fault not in _FAULT_MODES:
            raise PlanError(f"on_fault must be one of {', '.join(_FAULT_MODES)}, got {self.on_fault!r}")
        if not isinstance(self.max_attempts, int) or self.max_attempts < 1:
            raise PlanError(f"max_attempts must be an integer >= 1, got {self.max_attempts!r}")
        if self.max_retries is not None and (not isinstance(self.max_retries, int) or self.max_retries < 0):
            raise PlanError(f"max_retries must be an integer >= 0 or None, got {self.max_retries!r}")


@dataclass(frozen=True)
class TrialResult:
    """One trial: ``status`` ``finished`` | ``stopped``; ``result`` ``success`` (a goal reached),
    ``fault`` or ``stopped``; ``cost`` the measured trial cost (see the module docstring)."""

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

    def to_dict(self) -> dict[str, Any]:
        return {"trial_id": self.trial_id, "status": self.status, "result": self.result, "cost": self.cost,
                "node": self.node, "n_events": self.n_events, "attempts": self.attempts, "policy": self.policy,
                "level": self.level, "plan": list(self.plan)}


class ExecutionContext:
    """What a module sees: where it runs, which outcome group it follows, and the interfaces.

    ``successors`` are the nodes the module may report (the outcomes of the followed group);
    ``features`` is a dict the module may fill with sensor readings (recorded as JSON).
    """

    __slots__ = ("executive", "task", "trial_id", "node", "subtask", "description", "mode", "group",
                 "successors", "attempt", "retry", "operator", "robot", "features", "trial_index",
                 "operator_id", "condition")

    def __init__(self, executive, task, trial_id, node, subtask, description, mode, group, successors,
                 attempt, retry, operator, robot, trial_index, operator_id, condition):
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

    def __repr__(self) -> str:
        return f"ExecutionContext(node={self.node!r}, subtask={self.subtask!r}, mode={self.mode!r}, group={self.group})"


def choose_groups(task: Task, plan) -> dict[tuple[str, str], int]:
    """``(node, mode) -> group index`` the planner takes (the cheapest, Models I/II, Sec. 3.3) for the
    modes with several groups, under ``plan``; ties go to the first group."""
    multi = [(nid, m) for nid, n in task.nodes.items() for m, md in n.modes.items() if len(md.groups) > 1]
    if not multi:
        return {}
    E = expected_cost(task, plan).nodes
    out = {}
    for nid, m in multi:
        md = task.nodes[nid].modes[m]
        vals = [sum(o.p * (o.cost + E[o.to]) for o in g.outcomes) + g.failure_probability * g.failure_cost
                for g in md.groups]
        out[(nid, m)] = min(range(len(vals)), key=lambda i: (vals[i], i))
    return out


_PLAIN = frozenset((str, Success, Retry, Fault))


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
        (e.g. :class:`vaplan.sim.SimulatedModules`); :meth:`register` adds more.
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
        self._registered: dict[tuple[str, str], _Entry] = {}
        if modules is not None and self._provider is None:
            for (key, mode), fn in dict(modules).items():
                self._add(key, mode, fn, None)
        self._resolved: dict[tuple[str, str], _Entry | None] = {}
        self._tables: dict[int, dict] = {}
        self._groups_cache: dict[tuple[int, tuple[str, ...]], dict] = {}
        self._multi = any(len(md.groups) > 1 for n in task.nodes.values() for md in n.modes.values())
        self._loop: asyncio.AbstractEventLoop | None = None
        self._holding = False  # plain flags: set from any thread, read every step (cheap)
        self._stopping = False
        self._ids = (uuid.uuid4().hex[:12], itertools.count(1))
        self._polls = type(self.operator).poll is not OperatorInterface.poll
        self.trial_id: str | None = None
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
                 fixed: Module | None = None, timeout: float | None = None) -> Executive:
        """Register the implementations of a subtask (all its nodes) or of one node (overrides)."""
        if key not in self.task.subtasks and key not in self.task.nodes:
            raise PlanError(f"{key!r} is neither a subtask nor a node of {self.task.name!r}")
        for mode, fn in (("autonomous", autonomous), ("manual", manual), ("fixed", fixed)):
            if fn is not None:
                self._add(key, mode, fn, timeout)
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
        if e is None and self._provider is not None:
            fn = self._provider.module_for(node, mode)
            e = _Entry(fn, None) if fn is not None else None
        self._resolved[k] = e
        return e

    # -- control (thread-safe) -----------------------------------------------------------------
    def command(self, word: str) -> None:
        """``hold`` / ``resume`` / ``stop`` from any thread; hold and stop tell the robot first."""
        if word == "hold":
            self.robot.hold()
            self._holding = True
        elif word == "stop":
            self.robot.hold()
            self._stopping = True
        elif word == "resume":
            self._holding = False
            resume = getattr(self.robot, "resume", None)
            if resume is not None:
                resume()
        else:
            raise PlanError(f"unknown command {word!r}; use hold, resume or stop")
        self.log(word, {})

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
        """(node, mode, group) -> (successors, {to: outcome cost}, failure cost), per task version."""
        key = id(task)
        t = self._tables.get(key)
        if t is None:
            t = {}
            for nid, n in task.nodes.items():
                for m, md in n.modes.items():
                    for gi, g in enumerate(md.groups):
                        t[(nid, m, gi)] = (tuple(o.to for o in g.outcomes), {o.to: o.cost for o in g.outcomes},
                                           g.failure_cost)
            if len(self._tables) > 64:
                self._tables.clear()
            self._tables[key] = (t, task)  # keep the task alive so id() stays unique
            return t
        return t[0]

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
        """Run one trial from the start node to a goal, a trial-ending fault or a stop."""
        task = self.task
        nodes = task.nodes
        subtasks = task.subtasks
        policy = self.policy
        rec = self.recorder
        robot = self.robot
        failure = self.failure
        max_retries = failure.max_retries
        tid = trial_id if trial_id is not None else f"{self._ids[0]}-{next(self._ids[1])}"
        self.trial_id = tid
        self._stopping = False
        policy.start_trial(self)
        dynamic = policy.dynamic
        plan_s = ",".join(policy.plan)
        wall0, mono0 = time.time(), time.monotonic()
        rec.begin_trial({"trial_id": tid, "task": task.name, "policy": policy.name, "level": policy.level,
                         "plan": plan_s, "operator": operator_id, "condition": condition,
                         "trial_index": trial_index, "wall_start": wall0, "mono_start": mono0})
        clock = time.time
        mono = time.monotonic
        node = task.start
        attempt = 1
        handovers: dict[str, int] = {}
        override: str | None = None
        cost = 0.0
        cursor = wall0
        n_events = 0
        status, result = "finished", SUCCESS
        ctl = self._polls
        cur_task = task
        table = self._table(task)
        multi = self._multi
        timeout = self.timeout
        while True:
            n = nodes[node]
            if n.kind == "goal":
                break
            if ctl or self._holding or self._stopping:
                self._control()
                if self._stopping:
                    status = result = "stopped"
                    break
            if dynamic:
                policy.before_node(self, node)
                plan_s = ",".join(policy.plan)
                cur_task = policy.task
                table = self._table(cur_task)
            mode = override or policy.modes[node]
            override = None
            gi = self._group(cur_task, node, mode) if multi else 0
            succ, out_cost, fail_cost = table[(node, mode, gi)]
            entry = self._entry(node, mode)
            retries = 0
            while True:  # retries of this execution
                ctx = ExecutionContext(self, cur_task, tid, node, n.subtask, subtasks.get(n.subtask) if n.subtask else None,
                                       mode, gi, succ, attempt, retries, self.operator, robot, trial_index,
                                       operator_id, condition)
                if self._observers:
                    self._notify(1, ctx)
                w0 = clock()
                m0 = mono()
                if entry is None:
                    robot.hold()
                    out = Fault(f"no {mode} module registered for node {node!r}")
                else:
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
                w1 = clock()
                m1 = mono()
                tp = type(out)
                if tp is str:
                    out = Success(out)
                    tp = Success
                if tp is Success:
                    if out.to not in out_cost:
                        robot.hold()
                        out = Fault(f"module returned {out.to!r}, not a successor of {node!r} "
                                    f"(expected one of {', '.join(succ)})", out.duration)
                        tp = Fault
                elif tp is not Retry and tp is not Fault:
                    robot.hold()
                    out = Fault(f"module returned {type(out).__name__}, not a successor, Retry or Fault")
                    tp = Fault
                dur = out.duration
                if dur is None:
                    dur = m1 - m0
                start = cursor
                cursor = end = start + dur
                cost += dur
                ev_fail = None
                nxt = None
                reason = None
                if tp is Success:
                    res = SUCCESS
                    nxt = out.to
                    oc = out_cost[nxt]
                    cost += oc
                elif tp is Retry:
                    retries += 1
                    oc = None
                    reason = out.reason or None
                    if max_retries is not None and retries > max_retries:
                        tp = Fault
                        reason = f"more than {max_retries} retries"
                        res = FAULT
                    else:
                        res = RETRY_RESULT
                else:
                    res = FAULT
                    oc = None
                    reason = out.reason
                ends = False
                if tp is Fault:
                    if self._stopping:
                        ends = True
                    else:
                        how = failure.on_fault
                        if how == "reset" and attempt < failure.max_attempts:
                            pass
                        elif how == "operator" and MANUAL in n.modes and handovers.get(node, 0) < failure.max_attempts:
                            pass
                        else:
                            ends = True
                            ev_fail = fail_cost
                            cost += fail_cost
                feats = ctx.features
                event = {
                    "trial_id": tid, "operator": operator_id, "condition": condition, "trial_index": trial_index,
                    "node": node, "subtask": n.subtask, "mode": mode, "start": start, "end": end, "result": res,
                    "next_node": nxt, "level": policy.level, "plan": plan_s, "features": feats or None,
                    "policy": policy.name, "attempt": attempt, "group_index": gi, "reason": reason,
                    "wall_start": w0, "wall_end": w1, "mono_start": m0, "mono_end": m1,
                    "outcome_cost": oc, "failure_cost": ev_fail,
                }
                rec.add_event(event)
                n_events += 1
                if self._observers:
                    self._notify(2, ctx, event)
                if res == RETRY_RESULT:
                    if self._stopping:
                        break
                    continue
                break
            if self._stopping:
                status = result = "stopped"
                break
            if tp is Success:
                node = nxt
                continue
            if tp is Retry:  # stopped during retries
                status = result = "stopped"
                break
            if ends:
                result = FAULT
                break
            if failure.on_fault == "reset":
                attempt += 1
                node = task.start
                self.log("reset", {"attempt": attempt, "fault_node": n.id, "reason": reason})
            else:
                handovers[node] = handovers.get(node, 0) + 1
                override = MANUAL
                self.log("handover", {"node": node, "count": handovers[node], "reason": reason})
        rec.end_trial(tid, status=status, result=result, cost=cost, wall_end=time.time(), mono_end=time.monotonic(),
                      n_events=n_events)
        self.trial_id = None
        return TrialResult(tid, status, result, cost, node, n_events, attempt, policy.name, policy.level,
                           tuple(policy.plan))

    async def arun_trial(self, **kwargs) -> TrialResult:
        """:meth:`run_trial` from inside a running event loop (runs in a worker thread)."""
        return await asyncio.to_thread(self.run_trial, **kwargs)


class _Timeout(Exception):
    def __init__(self, seconds: float) -> None:
        super().__init__(seconds)
        self.seconds = seconds
