"""The executive's side of a console run: the trials in a worker thread (:class:`RunThread`),
the module observers that move the Run page's indicator, and :class:`ConsoleRecorder`, which
records as the run's recorder does and tells the run log in words."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from vaplan._text import plain
from vaplan.model import HOLD
from vaplan.runtime import Executive
from vaplan.web.paced_modules import answers_manual

if TYPE_CHECKING:
    from vaplan.web.run_controller import RunController

__all__ = ["RunThread", "ConsoleRecorder"]


class RunThread:
    """Runs ``trials`` trials of ``ex`` for ``controller`` (:meth:`run`, the thread's target) and
    observes its modules (:meth:`module_started`, :meth:`module_finished`)."""

    def __init__(self, controller: RunController, ex: Executive, trials: int, operator_id: str | None,
                 condition: str | None) -> None:
        self.c = controller
        self.ex = ex
        self.trials = trials
        self.operator_id = operator_id
        self.condition = condition
        ex.add_observer(module_started=self.module_started, module_finished=self.module_finished)

    def run(self) -> None:
        """The trials, one after another, until done, stopped, or an executive error (shown in
        the console; the robot holds)."""
        c, ex, board = self.c, self.ex, self.c.board
        try:
            for i in range(self.trials):
                if c.stop_requested.is_set():
                    break
                c.operator.new_trial()
                board.push(trial=i + 1)
                r = ex.run_trial(operator_id=self.operator_id, condition=self.condition,
                                 trial_index=c.next_trial_index(self.operator_id))
                board.push(last_result=r.to_dict())
                if r.status == "stopped":
                    break
        except Exception as exc:  # noqa: BLE001 - shown in the console, the server keeps running
            try:
                c.robot.hold()
            finally:
                board.log("error", f"executive error: {type(exc).__name__}: {exc}")
                board.push(error=f"{type(exc).__name__}: {exc}")
        finally:
            ex.close()
            c.desk.clear()
            board.push(status="idle", prompt=None, proposal=None, node=None, subtask=None, mode=None,
                       description=None, teleop=None)
            board.log("run", "run finished")

    def module_started(self, ctx) -> None:
        """The indicator (node, subtask, mode, level) and a live teleop widget for a manual
        module the provider answers with a person in the browser."""
        pol = ctx.executive.policy
        teleop = None
        inner = self.c.provider
        url = getattr(inner, "teleop_url", None)
        if ctx.mode == "manual" and url and answers_manual(inner, ctx.node):
            teleop = {"url": url, "node": ctx.node, "subtask": ctx.subtask, "description": ctx.description,
                      "retry": ctx.retry}
        self.c.board.push(node=ctx.node, subtask=ctx.subtask, description=ctx.description, mode=ctx.mode,
                          attempt=ctx.attempt, a_l=pol.level, trial_id=ctx.trial_id, teleop=teleop)
        if ctx.retry == 0:
            where = ctx.subtask or ctx.node
            self.c.board.log("module", f"{where} at {ctx.node}: {ctx.mode.upper()}")

    def module_finished(self, ctx, event) -> None:
        if self.c.board.state.get("teleop") is not None:
            self.c.board.push(teleop=None)


class ConsoleRecorder:
    """A recorder that forwards to ``inner`` (if any) and tells the console's log (``log(kind,
    text, **data)``) in words, never Python reprs; ``trial_begun(trial_id)`` is called as each
    trial starts."""

    def __init__(self, inner: Any, log: Callable[..., None], trial_begun: Callable[[str], None]) -> None:
        self.inner = inner
        self._log = log
        self._trial_begun = trial_begun

    def begin_trial(self, trial):
        if self.inner is not None:
            self.inner.begin_trial(trial)
        self._trial_begun(trial["trial_id"])
        level = "" if trial.get("level") is None else f", level {trial['level']}"
        self._log("trial", f"trial {trial['trial_id']} started (policy {trial['policy']}{level})")

    def add_event(self, event):
        if self.inner is not None:
            self.inner.add_event(event)
        if event["mode"] == HOLD:
            why = f" ({event['reason']})" if event.get("reason") else ""
            self._log("hold", f"{event['node']}: held {event['end'] - event['start']:.2f} s{why}, "
                              "recorded as a hold row (not module time)")
            return
        res = event["result"]
        nxt = f" -> {event['next_node']}" if event.get("next_node") else ""
        why = f" ({event['reason']})" if event.get("reason") else ""
        self._log("event", f"{event['node']} {event['mode']}: {res}{nxt}{why}, "
                           f"{event['end'] - event['start']:.2f} s", result=res, node=event["node"], mode=event["mode"])

    def end_trial(self, trial_id, **fields):
        if self.inner is not None:
            self.inner.end_trial(trial_id, **fields)
        self._log("trial", f"trial {trial_id} {fields.get('status')}: {fields.get('result')}, "
                           f"cost {fields.get('cost', 0.0):.2f}", result=fields.get("result"))

    def log(self, trial_id, kind, payload, *, wall, mono):
        if self.inner is not None:
            self.inner.log(trial_id, kind, payload, wall=wall, mono=mono)
        if kind == "level":
            self._log("level", f"A_L {payload.get('from')} -> {payload.get('to')} at {payload.get('node')}")
        elif kind in ("hold", "resume", "stop"):
            self._log(kind, f"{kind}: the robot {'holds still' if kind != 'resume' else 'resumes'}")
        else:  # key value pairs, never a Python repr
            self._log(kind, f"{kind}: {plain(payload)}")
