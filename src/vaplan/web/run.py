"""The Run page's back end: the executive in a worker thread, the browser operator, live push.

- :class:`Hub` fans JSON messages out to every connected console (every tab sees the same state).
- :class:`BrowserOperator` is the :class:`vaplan.runtime.OperatorInterface` of the console: a
  manual module becomes a prompt answered with success / retry / fault; the A_L slider's value is
  handed to the policy at the next subtask (thesis Alg. 2.1 step 4); hold / resume / stop go straight
  to the executive, which tells the robot to hold still first (Sec. 4.1.18).
- :class:`RunController` starts trials, keeps the snapshot a reconnecting tab restores, and holds
  the executive when the last console disconnects. So that the hold can engage at all, a run starts
  only while a console is connected (its WebSocket, ``/ws``); ``unattended=True`` starts one
  without, on purpose (a script driving the API): then nothing holds the robot until a console has
  connected and gone again.
- For tasks VAP cannot rank (not a chain) the policy is :class:`vaplan.runtime.OperatorLevel`: the
  operator picks a VAP+ ladder level (Alg. 3.1), again applied from the next subtask.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from typing import Any, cast

import vaplan
from vaplan._checks import check_int, check_level, check_number
from vaplan._text import plain, plural
from vaplan.data.schema import HOLD
from vaplan.errors import InputError, NotAChainError, VaplanError
from vaplan.model import Task
from vaplan.runtime import (
    RETRY,
    Adaptive,
    Executive,
    Fault,
    OperatorInterface,
    OperatorLevel,
    SimRobot,
    Success,
    VapThreshold,
)

__all__ = ["Hub", "BrowserOperator", "RunController", "PacedModules", "OUTCOMES", "answers_manual", "run_levels"]

#: What an operator may report for a manual module.
OUTCOMES = ("success", "retry", "fault")
#: Longest fault reason an operator may give (characters; longer ones are cut once).
MAX_REASON = 500
#: Longest log entry text kept and pushed (characters).
MAX_LOG_TEXT = 2000


class Hub:
    """Thread-safe fan-out of messages to connected consoles (one asyncio queue per client)."""

    def __init__(self, *, max_queue: int = 2000) -> None:
        self._clients: dict[int, tuple[asyncio.AbstractEventLoop, asyncio.Queue]] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self.max_queue = max_queue

    def add(self, loop: asyncio.AbstractEventLoop) -> tuple[int, asyncio.Queue]:
        q: asyncio.Queue = asyncio.Queue(self.max_queue)
        with self._lock:
            cid = next(self._ids)
            self._clients[cid] = (loop, q)
        return cid, q

    def remove(self, cid: int) -> int:
        """Forget a client; returns how many remain."""
        with self._lock:
            self._clients.pop(cid, None)
            return len(self._clients)

    @property
    def count(self) -> int:
        with self._lock:
            return len(self._clients)

    def publish(self, msg: dict[str, Any]) -> None:
        with self._lock:
            clients = list(self._clients.values())
        for loop, q in clients:
            try:
                loop.call_soon_threadsafe(_put, q, msg)
            except RuntimeError:  # the client's loop is closed
                pass


def _put(q: asyncio.Queue, msg: dict) -> None:
    try:
        q.put_nowait(msg)
    except asyncio.QueueFull:  # a stalled client: drop the oldest, keep the newest
        try:
            q.get_nowait()
            q.put_nowait(msg)
        except (asyncio.QueueEmpty, asyncio.QueueFull):
            pass


class BrowserOperator(OperatorInterface):
    """The console's operator interface (see the module docstring)."""

    def __init__(self, controller: RunController) -> None:
        self.c = controller
        self._last_subtask: str | None = None

    def new_trial(self) -> None:
        self._last_subtask = None

    def perform(self, ctx):
        return self.c._prompt_and_wait(ctx)

    def autonomy_level(self, current, *, maximum, subtask=None):
        first = self._last_subtask is None
        changed = subtask != self._last_subtask
        self._last_subtask = subtask
        want = self.c._pending_level
        if want is None or want == current or not (changed or first):
            return None
        return max(0, min(int(want), maximum))

    def propose(self, proposal, *, timeout):
        """Mixed initiative: show the planner's proposal with Approve / Decline; ``None`` on timeout."""
        return self.c._propose_and_wait(proposal, timeout)

    def notify(self, kind, message):
        self.c._log(kind, message)


def answers_manual(provider: Any, node: str) -> bool:
    """Whether a module provider answers ``node``'s manual mode itself, so the console must not
    prompt for it: its ``answers_manual`` attribute (a bool, or a callable taking the node id), or
    the older ``simulate_manual`` flag (simulated operators)."""
    flag = getattr(provider, "answers_manual", None)
    if flag is None:
        return bool(getattr(provider, "simulate_manual", False))
    return bool(flag(node)) if callable(flag) else bool(flag)


class PacedModules:
    """Wraps a module provider for the console: runs manual modes through the browser operator
    unless the provider answers them itself (see :func:`answers_manual`), and paces simulated
    executions in real time (``speed`` wall seconds per unit of reported duration), pausing while
    the robot holds. (The mode indicator follows the executive's observer hook,
    :meth:`vaplan.runtime.Executive.add_observer`.)"""

    def __init__(self, inner: Any, controller: RunController, *, speed: float | None) -> None:
        self.inner = inner
        self.c = controller
        self.speed = speed

    @property
    def provides_recovery(self) -> bool:
        """The wrapped provider's recovery modules (e.g. the door cell's reset) reach the executive."""
        return bool(getattr(self.inner, "provides_recovery", False))

    def module_for(self, node: str, mode: str):
        inner = self.inner.module_for(node, mode) if self.inner is not None else None
        c = self.c
        if mode == "manual" and (inner is None or not answers_manual(self.inner, node)):
            return c.operator.perform
        if inner is None:
            return None
        speed = self.speed

        if not speed or (mode == "manual" and getattr(self.inner, "live_manual", False)):
            return inner  # a live human's manual module takes its own (wall) time

        def paced(ctx):
            out = inner(ctx)
            dur = getattr(out, "duration", None)
            if speed and dur:
                if not c._sleep(min(float(dur) * speed, 30.0)):
                    return Fault("stopped by operator", dur)
            return out
        return paced


class RunController:
    """Drives one executive at a time for the console.

    Parameters
    ----------
    hub : Hub
    modules_factory : callable(Task) -> provider, optional
        A module provider (``module_for(node, mode)``) per task, e.g. ``vaplan.sim.SimulatedModules``;
        without one the Run page cannot start. Manual modes are answered in the browser.
    recorder : Recorder, optional
        Where the executive records (default: kept in memory).
    speed : float or None
        Wall seconds per unit of a simulated module's duration (``None``: no pacing).
    robot : optional
        The robot side (default :class:`vaplan.runtime.SimRobot`).
    """

    def __init__(self, hub: Hub, *, modules_factory: Callable[[Task], Any] | None = None, recorder: Any = None,
                 speed: float | None = 0.1, robot: Any = None, log_size: int = 300) -> None:
        self.hub = hub
        self.modules_factory = modules_factory
        self.recorder = recorder
        self.speed = speed
        self.robot = robot if robot is not None else SimRobot()
        #: ``on_trial(trial_id, task)`` when a trial starts (the console records the trial's task).
        self.on_trial: Callable[[str, Task], None] | None = None
        self.operator = BrowserOperator(self)
        self._lock = threading.RLock()
        self._log_entries: deque = deque(maxlen=log_size)
        self._seq = itertools.count(1)
        self._pending_level: int | None = None
        self._prompt: dict[str, Any] | None = None
        self._answer: Any = None
        self._answered = threading.Event()
        self._stop = threading.Event()
        self.executive: Executive | None = None
        self._thread: threading.Thread | None = None
        self._trial_counts: dict[str, int] = {}
        self.state: dict[str, Any] = {
            "available": modules_factory is not None, "status": "idle", "task": None, "task_name": None,
            "policy": None, "a_l": None, "a_l_pending": None, "a_l_max": None, "ranking": [],
            "trial_id": None, "trial": 0, "trials": 0, "node": None, "subtask": None, "description": None,
            "mode": None, "attempt": None, "prompt": None, "last_result": None, "operator": None, "error": None,
            "proposal": None, "teleop": None, "predicted": [], "best_level": None,
        }
        self._inner: Any = None
        self._proposal: dict[str, Any] | None = None
        self._verdict: bool | None = None
        self._decided = threading.Event()

    # -- snapshot / push ------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The whole run state plus the recent log (what a reconnecting tab restores); ``rev``
        increases with every change so a client can drop stale copies."""
        with self._lock:
            return dict(self.state, log=list(self._log_entries), clients=self.hub.count)

    def _push(self, **changes: Any) -> None:
        with self._lock:
            self.state.update(changes)
            self.state["rev"] = self.state.get("rev", 0) + 1
            msg = {"type": "state", "state": dict(self.state, clients=self.hub.count)}
        self.hub.publish(msg)

    def _log(self, kind: str, text: str, **data: Any) -> None:
        if len(text) > MAX_LOG_TEXT:  # cut once, here: the log keeps and broadcasts the short form
            text = text[:MAX_LOG_TEXT] + f"... ({len(text)} characters)"
        entry = {"seq": next(self._seq), "t": time.time(), "kind": kind, "text": text}
        if data:
            entry["data"] = data
        with self._lock:
            self._log_entries.append(entry)
        self.hub.publish({"type": "log", "entry": entry})

    @property
    def active(self) -> bool:
        t = self._thread
        return t is not None and t.is_alive()

    # -- commands from the console -------------------------------------------------------------
    def start(self, task: Task, *, task_id: str, a_l: int | None = None, trials: int = 1,
              operator_id: str | None = None, condition: str | None = None, policy: str = "vap",
              proposal_timeout: float | None = 30.0, on_timeout: str = "decline",
              unattended: bool = False) -> dict[str, Any]:
        """Start ``trials`` trials. ``policy="vap"`` (default: VAP with the A_L slider, or the
        operator's ladder level for a non-chain task) or ``"adaptive"`` (Sec. 5.1 re-planning with
        mixed initiative: each plan change the planner proposes after :meth:`update` is shown with
        Approve / Decline; unanswered after ``proposal_timeout`` seconds it is declined, or applied
        with ``on_timeout="apply"``). With no console connected the start is refused
        (:class:`~vaplan.web._http.Conflict`) unless ``unattended`` (see the module docstring)."""
        if self.modules_factory is None:
            raise InputError("no executive attached: start the console with --demo (simulated robot) or pass "
                             "modules to vaplan.web.create_app", place="run")
        trials = check_int(trials, "trials", low=1, high=10_000, place="trials")
        with self._lock:
            if self.active:
                raise InputError("a run is already active; stop it first", place="run")
            if policy == "adaptive":
                chosen, ranking, maximum, a_l = self._adaptive(task, a_l, proposal_timeout, on_timeout)
            elif policy == "vap":
                chosen, ranking, maximum, a_l = self._policy(task, a_l)
            else:
                raise InputError(f"policy must be 'vap' or 'adaptive', got {policy!r}", place="policy")
            if self.hub.count == 0 and not unattended:  # the request is good, but nothing could hold the robot
                from vaplan.web._http import Conflict

                raise Conflict("run: no console is connected, so the safety hold (the robot holds still when "
                               "the last console goes away) could not engage; open the console first, or start "
                               'with "unattended": true to run without it')
            self._stop.clear()
            self._proposal = None
            self._answered.clear()
            self._prompt = None
            self._pending_level = a_l
            self.robot_resume()
            self._inner = self.modules_factory(task)
            provider = PacedModules(self._inner, self, speed=self.speed)
            rec = _Tap(self.recorder, self) if self.recorder is not None else _Tap(None, self)
            ex = Executive(task, chosen, modules=provider, operator=self.operator, robot=self.robot, recorder=rec)
            ex.add_observer(module_started=self._module_started, module_finished=self._module_finished)
            self.executive = ex
            rows, best = _levels_of(task, chosen.name == "vap")
            self.state.update(status="running", task=task_id, task_name=task.name, policy=chosen.name,
                              a_l=chosen.level, a_l_pending=a_l, a_l_max=maximum, ranking=list(ranking), trial=0,
                              trials=trials, node=None, subtask=None, description=None, mode=None, prompt=None,
                              last_result=None, operator=operator_id, error=None, proposal=None, teleop=None,
                              predicted=rows, best_level=best)
            self._thread = threading.Thread(target=self._run, args=(ex, trials, operator_id, condition),
                                            name="vaplan-console-executive", daemon=True)
            self._thread.start()
        self._log("run", f"started {plural(trials, 'trial')} of {task.name}, policy {chosen.name}, "
                         f"{'A_L' if chosen.name == 'vap' else 'level'} {a_l}")
        self._push()
        return self.snapshot()

    def _policy(self, task: Task, a_l: int | None):
        try:
            v = vaplan.vap(task)
            k = len(v.ranking)
            if a_l is None:
                a_l = min(v.levels, key=lambda lv: (lv.expected_cost, lv.level)).level
            a_l = check_level(a_l, k, name="A_L", place="a_l")
            return VapThreshold(a_l), v.ranking, k, a_l
        except NotAChainError:
            ladder = vaplan.levels(task)
            k = len(ladder.levels) - 1
            if a_l is None:
                a_l = ladder.optimal_level
            a_l = check_level(a_l, k, name="A_L", place="a_l")
            return OperatorLevel(a_l), (), k, a_l

    def _adaptive(self, task: Task, a_l: int | None, timeout: Any, on_timeout: Any):
        ladder = vaplan.levels(task)
        k = len(ladder.levels) - 1
        target: int | str
        if a_l is None:  # follow the optimal level as it moves
            target, a_l = "optimal", ladder.optimal_level
        else:
            target = a_l = check_level(a_l, k, name="A_L", place="a_l")
        if timeout is not None:  # seconds
            timeout = check_number(timeout, "proposal_timeout", low=0, high=3600, low_open=True,
                                   place="proposal_timeout")
        if on_timeout not in ("apply", "decline"):
            raise InputError(f"on_timeout must be 'apply' or 'decline', got {on_timeout!r}", place="on_timeout")
        pol = Adaptive(target=target, mixed_initiative=True, proposal_timeout=timeout, on_timeout=on_timeout)
        return pol, (), k, a_l

    def update(self, changes: Any) -> dict[str, Any]:
        """New parameter values (``{key path: value}``) for the adaptive policy: it re-plans before
        the next node and, if the plan changes, proposes the change to the operator."""
        ex = self.executive
        if ex is None or not self.active or not isinstance(ex.policy, Adaptive):
            raise InputError("no adaptive run is active (start one with policy 'adaptive')", place="update")
        if not isinstance(changes, dict) or not changes:
            raise InputError("changes must be a non-empty object {parameter path: value}", place="changes")
        try:
            cast(Task, ex.policy.task).with_values(changes)  # range and path check before it reaches the planner
        except (KeyError, TypeError, ValueError, VaplanError) as exc:
            raise InputError(f"bad changes: {exc}", place="changes") from None
        ex.policy.update(changes)
        self._log("update", f"new parameter values: {', '.join(f'{k} = {v}' for k, v in changes.items())}")
        return self.snapshot()

    def answer_proposal(self, proposal_id: str, approve: Any) -> dict[str, Any]:
        """Approve (``True``) or decline (``False``) the open proposal."""
        if not isinstance(approve, bool):
            raise InputError("approve must be true or false", place="approve")
        with self._lock:
            p = self._proposal
            if p is None or p["id"] != proposal_id:
                raise InputError("that proposal is no longer open", place="proposal")
            self._verdict = approve
            self._proposal = None
            self._decided.set()
        self._log("proposal", f"operator {'approved' if approve else 'declined'}: {p['text']}")
        self._push(proposal=None)
        return self.snapshot()

    def _propose_and_wait(self, proposal, timeout: float | None) -> bool | None:
        deadline = None if timeout is None else time.time() + timeout
        p = {"id": uuid.uuid4().hex[:12], "text": proposal.describe(), "detail": proposal.to_dict(),
             "on_timeout": getattr(getattr(self.executive, "policy", None), "on_timeout", "decline"),
             "timeout": timeout, "deadline": deadline}
        with self._lock:
            self._decided.clear()
            self._verdict = None
            self._proposal = p
        self._log("proposal", f"the planner proposes: {p['text']}")
        self._push(proposal=p)
        while not self._decided.wait(0.05):
            if self._stop.is_set() or (deadline is not None and time.time() >= deadline):
                with self._lock:
                    if self._decided.is_set():
                        break
                    self._proposal = None
                self._log("proposal", "proposal " + ("dropped: stopping" if self._stop.is_set() else "timed out"))
                self._push(proposal=None)
                return None
        with self._lock:
            return self._verdict

    def robot_resume(self) -> None:
        resume = getattr(self.robot, "resume", None)
        if resume is not None:
            resume()

    def command(self, word: str) -> dict[str, Any]:
        if word not in ("hold", "resume", "stop"):
            raise InputError(f"unknown command {word!r}; use hold, resume or stop", place="command")
        ex = self.executive
        if ex is None or not self.active:
            raise InputError("no run is active", place="command")
        if word == "stop":
            self._stop.set()
            self._cancel_live()
        ex.command(word, reason="operator hold" if word == "hold" else None)  # the robot holds first
        status = {"hold": "holding", "resume": "running", "stop": "stopping"}[word]
        self._push(status=status)
        return self.snapshot()

    def set_level(self, a_l: Any) -> dict[str, Any]:
        k = self.state.get("a_l_max")
        if k is None:
            raise InputError("no run has been started", place="a_l")
        a_l = check_level(a_l, k, name="A_L", place="a_l")
        self._pending_level = a_l
        self._log("level", f"A_L set to {a_l}: applies from the next subtask")
        self._push(a_l_pending=a_l)
        return self.snapshot()

    def answer(self, prompt_id: str, outcome: str, *, successor: str | None = None, reason: str | None = None) -> dict[str, Any]:
        if reason is not None and len(reason) > MAX_REASON:  # cut once: the fault and the log get the same text
            reason = reason[:MAX_REASON] + "..."
        with self._lock:
            p = self._prompt
            if p is None or p["id"] != prompt_id:
                raise InputError("that prompt is no longer open", place="prompt")
            if outcome not in OUTCOMES:
                raise InputError(f"outcome must be one of {', '.join(OUTCOMES)}, got {outcome!r}", place="outcome")
            if outcome == "success":
                succ = p["successors"]
                if successor is None and len(succ) == 1:
                    successor = succ[0]
                if successor not in succ:
                    raise InputError(f"successor must be one of {', '.join(succ)}", place="successor")
                self._answer = Success(cast(str, successor))
            elif outcome == "retry":
                self._answer = RETRY
            else:
                self._answer = Fault(reason or "reported by operator")
            self._prompt = None
            self._answered.set()
        self._log("operator", f"operator reported {outcome}" + (f" -> {successor}" if outcome == "success" else "")
                  + (f": {reason}" if outcome == "fault" and reason else ""))
        self._push(prompt=None)
        return self.snapshot()

    def disconnected(self, remaining: int) -> None:
        """A console went away; with none left, hold the executive (the robot holds still)."""
        if remaining == 0 and self.active and self.state["status"] == "running":
            try:
                cast(Executive, self.executive).command("hold", reason="console disconnected")
            except Exception:  # noqa: BLE001 - never let a disconnect crash the server
                return
            self._log("hold", "console disconnected: holding until an operator resumes")
            self._push(status="holding")

    @property
    def holding(self) -> bool:
        """Whether the running executive is held (a live teleop session's clock stops meanwhile)."""
        ex = self.executive
        return ex is not None and self.active and ex.holding

    def wait(self, timeout: float = 10.0) -> bool:
        """Wait for the worker thread to finish (tests)."""
        t = self._thread
        if t is not None:
            t.join(timeout)
        return not self.active

    def _cancel_live(self) -> None:
        """Stop: end a manual module the provider is running with a live human (its ``cancel()``)."""
        cancel = getattr(self._inner, "cancel", None)
        if cancel is not None:
            try:
                cancel()
            except Exception:  # noqa: BLE001 - stopping must not fail
                pass

    def shutdown(self) -> None:
        if self.active:
            self._stop.set()
            self._cancel_live()
            try:
                cast(Executive, self.executive).command("stop")
            except Exception:  # noqa: BLE001
                pass
            self.wait(5.0)

    # -- called from the executive's thread ----------------------------------------------------
    def _run(self, ex: Executive, trials: int, operator_id: str | None, condition: str | None) -> None:
        try:
            for i in range(trials):
                if self._stop.is_set():
                    break
                key = operator_id or ""
                self._trial_counts[key] = self._trial_counts.get(key, 0) + 1
                self.operator.new_trial()
                self._push(trial=i + 1)
                r = ex.run_trial(operator_id=operator_id, condition=condition, trial_index=self._trial_counts[key])
                self._push(last_result=r.to_dict())
                if r.status == "stopped":
                    break
        except Exception as exc:  # noqa: BLE001 - shown in the console, the server keeps running
            try:
                self.robot.hold()
            finally:
                self._log("error", f"executive error: {type(exc).__name__}: {exc}")
                self._push(error=f"{type(exc).__name__}: {exc}")
        finally:
            ex.close()
            with self._lock:
                self._prompt = None
                self._proposal = None
            self._push(status="idle", prompt=None, proposal=None, node=None, subtask=None, mode=None, description=None,
                       teleop=None)
            self._log("run", "run finished")

    def _trial_begun(self, trial_id: str) -> None:
        """Tell ``on_trial`` (e.g. the trial store's task registry) which task the trial runs."""
        hook, ex = self.on_trial, self.executive
        if hook is None or ex is None:
            return
        try:
            hook(trial_id, ex.task)
        except Exception as exc:  # noqa: BLE001 - the trial runs on; the log says what failed
            self._log("error", f"could not record the task of trial {trial_id}: {type(exc).__name__}: {exc}")

    def _module_started(self, ctx) -> None:
        pol = ctx.executive.policy
        teleop = None
        url = getattr(self._inner, "teleop_url", None)
        if ctx.mode == "manual" and url and answers_manual(self._inner, ctx.node):
            teleop = {"url": url, "node": ctx.node, "subtask": ctx.subtask, "description": ctx.description,
                      "retry": ctx.retry}
        self._push(node=ctx.node, subtask=ctx.subtask, description=ctx.description, mode=ctx.mode,
                   attempt=ctx.attempt, a_l=pol.level, trial_id=ctx.trial_id, teleop=teleop)
        if ctx.retry == 0:
            where = ctx.subtask or ctx.node
            self._log("module", f"{where} at {ctx.node}: {ctx.mode.upper()}")

    def _module_finished(self, ctx, event) -> None:
        if self.state.get("teleop") is not None:
            self._push(teleop=None)

    def _sleep(self, seconds: float) -> bool:
        """Sleep ``seconds`` of robot time, frozen while the robot holds; ``False`` on stop."""
        left = seconds
        held = getattr(self.robot, "held", None)
        while left > 0:
            if self._stop.is_set():
                return False
            if held is not None and held.is_set():
                time.sleep(0.02)
                continue
            dt = min(0.02, left)
            time.sleep(dt)
            left -= dt
        return not self._stop.is_set()

    def _prompt_and_wait(self, ctx):
        prompt = {"id": uuid.uuid4().hex[:12], "node": ctx.node, "subtask": ctx.subtask,
                  "description": ctx.description, "successors": list(ctx.successors), "attempt": ctx.attempt,
                  "retry": ctx.retry, "trial_id": ctx.trial_id}
        with self._lock:
            self._answered.clear()
            self._answer = None
            self._prompt = prompt
        self._log("prompt", f"manual: {ctx.subtask or ctx.node} at {ctx.node}: waiting for the operator")
        self._push(prompt=prompt)
        while not self._answered.wait(0.05):
            if self._stop.is_set():
                with self._lock:
                    self._prompt = None
                self._push(prompt=None)
                return Fault("stopped by operator")
        return self._answer


class _Tap:
    """A recorder that forwards to ``inner`` (if any) and reports to the console's log."""

    def __init__(self, inner: Any, c: RunController) -> None:
        self.inner = inner
        self.c = c

    def begin_trial(self, trial):
        if self.inner is not None:
            self.inner.begin_trial(trial)
        self.c._trial_begun(trial["trial_id"])
        level = "" if trial.get("level") is None else f", level {trial['level']}"
        self.c._log("trial", f"trial {trial['trial_id']} started (policy {trial['policy']}{level})")

    def add_event(self, event):
        if self.inner is not None:
            self.inner.add_event(event)
        if event["mode"] == HOLD:
            why = f" ({event['reason']})" if event.get("reason") else ""
            self.c._log("hold", f"{event['node']}: held {event['end'] - event['start']:.2f} s{why}, "
                                "recorded as a hold row (not module time)")
            return
        res = event["result"]
        nxt = f" -> {event['next_node']}" if event.get("next_node") else ""
        why = f" ({event['reason']})" if event.get("reason") else ""
        self.c._log("event", f"{event['node']} {event['mode']}: {res}{nxt}{why}, "
                             f"{event['end'] - event['start']:.2f} s", result=res, node=event["node"], mode=event["mode"])

    def end_trial(self, trial_id, **fields):
        if self.inner is not None:
            self.inner.end_trial(trial_id, **fields)
        self.c._log("trial", f"trial {trial_id} {fields.get('status')}: {fields.get('result')}, "
                             f"cost {fields.get('cost', 0.0):.2f}", result=fields.get("result"))

    def log(self, trial_id, kind, payload, *, wall, mono):
        if self.inner is not None:
            self.inner.log(trial_id, kind, payload, wall=wall, mono=mono)
        if kind == "level":
            self.c._log("level", f"A_L {payload.get('from')} -> {payload.get('to')} at {payload.get('node')}")
        elif kind in ("hold", "resume", "stop"):
            self.c._log(kind, f"{kind}: the robot {'holds still' if kind != 'resume' else 'resumes'}")
        else:  # key value pairs, never a Python repr
            self.c._log(kind, f"{kind}: {plain(payload)}")


def _predicted(task: Task, vap: bool) -> list[dict[str, Any]]:
    """Per level (A_L for VAP, the VAP+ level otherwise) the planner's E(start) -- ``None`` when the
    plan never finishes (E = +inf) -- and its success probability P(reach a goal), for the Run page."""
    return _levels_of(task, vap)[0]


def _levels_of(task: Task, vap: bool) -> tuple[list[dict[str, Any]], int | None]:
    """:func:`_predicted`'s rows and the best level: VAP's cheapest A_L (the lowest of equals, the
    level a run starts at by default), or the ladder's optimal level (the Plan page's ★); ``None``
    when no level finishes. ``([], None)`` when the planner refuses the task."""
    try:
        if vap:
            rows = [_level_row(lv) for lv in vaplan.vap(task).levels]
            finite = [r for r in rows if r["expected_cost"] is not None]
            return rows, (min(finite, key=lambda r: (r["expected_cost"], r["level"]))["level"] if finite else None)
        ladder = vaplan.levels(task)
    except VaplanError:
        return [], None
    rows = [_level_row(lv) for lv in ladder.levels]
    return rows, ladder.optimal_level if rows[ladder.optimal_level]["expected_cost"] is not None else None


def _level_row(lv) -> dict[str, Any]:
    e = lv.expected_cost
    sp = getattr(lv, "success_probability", None)
    return {"level": lv.level, "expected_cost": None if e is None or not math.isfinite(e) else float(e),
            "success_probability": None if sp is None else float(sp)}


def run_levels(task: Task) -> dict[str, Any]:
    """What the Run page's level slider chooses between for ``task`` before a run starts: the
    policy the ``vap`` choice runs (``"vap"``, VAP's A_L on a chain, or ``"vap+"``, the operator's
    ladder level), each level's predicted E(start) and P(success) (as the run state's
    ``predicted``) and the best level (``best_level``, as the run state's; ``None`` when none
    finishes)."""
    from vaplan.planners.vap import chain

    try:
        chain(task)
        policy = "vap"
    except NotAChainError:
        policy = "vap+"
    rows, best = _levels_of(task, policy == "vap")
    return {"policy": policy, "levels": rows, "best_level": best, "units": task.units}
