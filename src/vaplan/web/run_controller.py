"""The Run page's back end: :class:`RunController` starts trials of the runtime executive in a
worker thread and carries out the console's commands.

Its parts, one job each: the live state and log (:class:`~vaplan.web.hub.RunBoard`, published
through the :class:`~vaplan.web.hub.Hub`), the open prompt and proposal
(:class:`~vaplan.web.operator_desk.OperatorDesk`, answered by the
:class:`~vaplan.web.operator_desk.BrowserOperator`), the paced module provider
(:class:`~vaplan.web.paced_modules.PacedModules`) and the trials' thread
(:class:`~vaplan.web.run_thread.RunThread`).

- Hold / resume / stop go straight to the executive, which tells the robot to hold still first
  (Sec. 4.1.18). The controller holds the executive when the last console disconnects; so that
  the hold can engage at all, a run starts only while a console is connected (its WebSocket,
  ``/ws``); ``unattended=True`` starts one without, on purpose (a script driving the API): then
  nothing holds the robot until a console has connected and gone again.
- For tasks VAP cannot rank (not a chain) the policy is :class:`vaplan.runtime.OperatorLevel`: the
  operator picks a VAP+ ladder level (Alg. 3.1), applied from the next subtask.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, cast

import vaplan
from vaplan._checks import check_choice, check_int, check_level, check_number, reject
from vaplan._text import plural
from vaplan.errors import InputError, NotAChainError, VaplanError
from vaplan.model import Task
from vaplan.runtime import Adaptive, Executive, OperatorLevel, SimRobot, VapThreshold
from vaplan.web.hub import Hub, RunBoard
from vaplan.web.operator_desk import BrowserOperator, OperatorDesk
from vaplan.web.paced_modules import PacedModules
from vaplan.web.run_levels import levels_of
from vaplan.web.run_thread import ConsoleRecorder, RunThread

__all__ = ["RunController"]


def _idle_state(available: bool) -> dict[str, Any]:
    return {
        "available": available, "status": "idle", "task": None, "task_name": None,
        "policy": None, "a_l": None, "a_l_pending": None, "a_l_max": None, "ranking": [],
        "trial_id": None, "trial": 0, "trials": 0, "node": None, "subtask": None, "description": None,
        "mode": None, "attempt": None, "prompt": None, "last_result": None, "operator": None, "error": None,
        "proposal": None, "teleop": None, "predicted": [], "best_level": None,
    }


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
    log_size : int
        Log entries kept for a reconnecting tab.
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
        self.board = RunBoard(hub, _idle_state(modules_factory is not None), log_size=log_size)
        self.state = self.board.state
        #: Set when the operator stops the run (the trials' thread, prompts and paced sleeps end).
        self.stop_requested = threading.Event()
        self.desk = OperatorDesk(self.board, self.stop_requested)
        self.operator = BrowserOperator(self)
        #: The level the operator last chose (applied from the next subtask).
        self.pending_level: int | None = None
        #: The running task's module provider (the one ``modules_factory`` made).
        self.provider: Any = None
        self.executive: Executive | None = None
        self._thread: threading.Thread | None = None
        self._trial_counts: dict[str, int] = {}

    # -- state ---------------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The whole run state plus the recent log (what a reconnecting tab restores); ``rev``
        increases with every change so a client can drop stale copies."""
        return self.board.snapshot()

    @property
    def active(self) -> bool:
        t = self._thread
        return t is not None and t.is_alive()

    @property
    def holding(self) -> bool:
        """Whether the running executive is held (a live teleop session's clock stops meanwhile)."""
        ex = self.executive
        return ex is not None and self.active and ex.holding

    def next_trial_index(self, operator_id: str | None) -> int:
        """The next trial's index for ``operator_id`` (counted over this controller's runs)."""
        key = operator_id or ""
        self._trial_counts[key] = self._trial_counts.get(key, 0) + 1
        return self._trial_counts[key]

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
        with self.board.lock:
            if self.active:
                raise InputError("a run is already active; stop it first", place="run")
            check_choice(policy, "policy", ("vap", "adaptive"), place="policy")
            if policy == "adaptive":
                chosen, ranking, maximum, a_l = self._adaptive(task, a_l, proposal_timeout, on_timeout)
            else:
                chosen, ranking, maximum, a_l = self._policy(task, a_l)
            if self.hub.count == 0 and not unattended:  # the request is good, but nothing could hold the robot
                from vaplan.web._http import Conflict

                raise Conflict("run: no console is connected, so the safety hold (the robot holds still when "
                               "the last console goes away) could not engage; open the console first, or start "
                               'with "unattended": true to run without it')
            self.stop_requested.clear()
            self.desk.reset()
            self.pending_level = a_l
            self.robot_resume()
            self.provider = self.modules_factory(task)
            paced = PacedModules(self.provider, self, speed=self.speed)
            rec = ConsoleRecorder(self.recorder, self.board.log, self._trial_begun)
            ex = Executive(task, chosen, modules=paced, operator=self.operator, robot=self.robot, recorder=rec)
            runner = RunThread(self, ex, trials, operator_id, condition)
            self.executive = ex
            rows, best = levels_of(task, chosen.name == "vap")
            self.state.update(status="running", task=task_id, task_name=task.name, policy=chosen.name,
                              a_l=chosen.level, a_l_pending=a_l, a_l_max=maximum, ranking=list(ranking), trial=0,
                              trials=trials, node=None, subtask=None, description=None, mode=None, prompt=None,
                              last_result=None, operator=operator_id, error=None, proposal=None, teleop=None,
                              predicted=rows, best_level=best)
            self._thread = threading.Thread(target=runner.run, name="vaplan-console-executive", daemon=True)
            self._thread.start()
        self.board.log("run", f"started {plural(trials, 'trial')} of {task.name}, policy {chosen.name}, "
                              f"{'A_L' if chosen.name == 'vap' else 'level'} {a_l}")
        self.board.push()
        return self.snapshot()

    def _policy(self, task: Task, a_l: int | None):
        try:
            v = vaplan.vap(task)
            k = len(v.ranking)
            if a_l is None:
                a_l = min(v.levels, key=lambda level: (level.expected_cost, level.level)).level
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
        check_choice(on_timeout, "on_timeout", ("apply", "decline"), place="on_timeout")
        pol = Adaptive(target=target, mixed_initiative=True, proposal_timeout=timeout, on_timeout=on_timeout)
        return pol, (), k, a_l

    def update(self, changes: Any) -> dict[str, Any]:
        """New parameter values (``{key path: value}``) for the adaptive policy: it re-plans before
        the next node and, if the plan changes, proposes the change to the operator."""
        ex = self.executive
        if ex is None or not self.active or not isinstance(ex.policy, Adaptive):
            raise InputError("no adaptive run is active (start one with policy 'adaptive')", place="update")
        if not isinstance(changes, dict) or not changes:
            reject(changes, "changes", "a non-empty object {parameter path: value}", place="changes")
        try:
            cast(Task, ex.policy.task).with_values(changes)  # range and path check before it reaches the planner
        except (KeyError, TypeError, ValueError, VaplanError) as exc:
            raise InputError(f"bad changes: {exc}", place="changes") from None
        ex.policy.update(changes)
        self.board.log("update", f"new parameter values: {', '.join(f'{k} = {v}' for k, v in changes.items())}")
        return self.snapshot()

    def answer_proposal(self, proposal_id: str, approve: Any) -> dict[str, Any]:
        """Approve (``True``) or decline (``False``) the open proposal."""
        self.desk.answer_proposal(proposal_id, approve)
        return self.snapshot()

    def answer(self, prompt_id: str, outcome: str, *, successor: str | None = None,
               reason: str | None = None) -> dict[str, Any]:
        """The operator's outcome (``success`` with its ``successor``, ``retry`` or ``fault`` with
        its ``reason``) for the open manual prompt ``prompt_id``."""
        self.desk.answer(prompt_id, outcome, successor=successor, reason=reason)
        return self.snapshot()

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
            self.stop_requested.set()
            self._cancel_live()
        ex.command(word, reason="operator hold" if word == "hold" else None)  # the robot holds first
        status = {"hold": "holding", "resume": "running", "stop": "stopping"}[word]
        self.board.push(status=status)
        return self.snapshot()

    def set_level(self, a_l: Any) -> dict[str, Any]:
        k = self.state.get("a_l_max")
        if k is None:
            raise InputError("no run has been started", place="a_l")
        a_l = check_level(a_l, k, name="A_L", place="a_l")
        self.pending_level = a_l
        self.board.log("level", f"A_L set to {a_l}: applies from the next subtask")
        self.board.push(a_l_pending=a_l)
        return self.snapshot()

    def disconnected(self, remaining: int) -> None:
        """A console went away; with none left, hold the executive (the robot holds still)."""
        if remaining == 0 and self.active and self.state["status"] == "running":
            try:
                cast(Executive, self.executive).command("hold", reason="console disconnected")
            except Exception:  # noqa: BLE001 - never let a disconnect crash the server
                return
            self.board.log("hold", "console disconnected: holding until an operator resumes")
            self.board.push(status="holding")

    def wait(self, timeout: float = 10.0) -> bool:
        """Wait for the worker thread to finish (tests)."""
        t = self._thread
        if t is not None:
            t.join(timeout)
        return not self.active

    def shutdown(self) -> None:
        if self.active:
            self.stop_requested.set()
            self._cancel_live()
            try:
                cast(Executive, self.executive).command("stop")
            except Exception:  # noqa: BLE001
                pass
            self.wait(5.0)

    # -- helpers -------------------------------------------------------------------------------
    def _cancel_live(self) -> None:
        """Stop: end a manual module the provider is running with a live human (its ``cancel()``)."""
        cancel = getattr(self.provider, "cancel", None)
        if cancel is not None:
            try:
                cancel()
            except Exception:  # noqa: BLE001 - stopping must not fail
                pass

    def _trial_begun(self, trial_id: str) -> None:
        """Tell ``on_trial`` (e.g. the trial store's task registry) which task the trial runs."""
        hook, ex = self.on_trial, self.executive
        if hook is None or ex is None:
            return
        try:
            hook(trial_id, ex.task)
        except Exception as exc:  # noqa: BLE001 - the trial runs on; the log says what failed
            self.board.log("error", f"could not record the task of trial {trial_id}: {type(exc).__name__}: {exc}")
