"""The console's operator: :class:`BrowserOperator` (the :class:`vaplan.runtime.OperatorInterface`
the executive talks to) and :class:`OperatorDesk`, the open manual prompt and the open plan
proposal it waits on until the browser answers.

A manual module becomes a prompt answered with success / retry / fault; the A_L slider's value is
handed to the policy at the next subtask (thesis Alg. 2.1 step 4); a planner's proposal (mixed
initiative, Sec. 5.1) is shown with Approve / Decline.
"""

from __future__ import annotations

import threading
import time
import uuid
from typing import TYPE_CHECKING, Any, cast

from vaplan._checks import check_choice, reject
from vaplan.errors import InputError
from vaplan.runtime import RETRY, Fault, OperatorInterface, Success
from vaplan.web.hub import RunBoard

if TYPE_CHECKING:
    from vaplan.web.run_controller import RunController

__all__ = ["BrowserOperator", "OperatorDesk", "OUTCOMES", "MAX_REASON"]

#: What an operator may report for a manual module.
OUTCOMES = ("success", "retry", "fault")
#: Longest fault reason an operator may give (characters; longer ones are cut once).
MAX_REASON = 500


class OperatorDesk:
    """The open prompt and proposal of a run, shown on ``board``; the executive's thread waits in
    :meth:`prompt_and_wait` / :meth:`propose_and_wait` until :meth:`answer` /
    :meth:`answer_proposal` (the browser) or ``stop`` (a set event) ends the wait."""

    def __init__(self, board: RunBoard, stop: threading.Event) -> None:
        self.board = board
        self.stop = stop
        self._prompt: dict[str, Any] | None = None
        self._answer: Any = None
        self._answered = threading.Event()
        self._proposal: dict[str, Any] | None = None
        self._verdict: bool | None = None
        self._decided = threading.Event()

    def clear(self) -> None:
        """No prompt and no proposal open (a run ends)."""
        with self.board.lock:
            self._prompt = None
            self._proposal = None

    def reset(self) -> None:
        """Nothing open and no answer waiting (a run starts)."""
        with self.board.lock:
            self._proposal = None
            self._answered.clear()
            self._prompt = None

    # -- manual prompts ------------------------------------------------------------------------
    def prompt_and_wait(self, ctx):
        """Show a manual module's prompt and wait for the operator's outcome (a fault on stop)."""
        prompt = {"id": uuid.uuid4().hex[:12], "node": ctx.node, "subtask": ctx.subtask,
                  "description": ctx.description, "successors": list(ctx.successors), "attempt": ctx.attempt,
                  "retry": ctx.retry, "trial_id": ctx.trial_id}
        with self.board.lock:
            self._answered.clear()
            self._answer = None
            self._prompt = prompt
        self.board.log("prompt", f"manual: {ctx.subtask or ctx.node} at {ctx.node}: waiting for the operator")
        self.board.push(prompt=prompt)
        while not self._answered.wait(0.05):
            if self.stop.is_set():
                with self.board.lock:
                    self._prompt = None
                self.board.push(prompt=None)
                return Fault("stopped by operator")
        return self._answer

    def answer(self, prompt_id: str, outcome: str, *, successor: str | None = None,
               reason: str | None = None) -> None:
        """The operator's outcome for the open prompt ``prompt_id``."""
        if reason is not None and len(reason) > MAX_REASON:  # cut once: the fault and the log get the same text
            reason = reason[:MAX_REASON] + "..."
        with self.board.lock:
            p = self._prompt
            if p is None or p["id"] != prompt_id:
                raise InputError("that prompt is no longer open", place="prompt")
            check_choice(outcome, "outcome", OUTCOMES, place="outcome")
            if outcome == "success":
                succ = p["successors"]
                if successor is None and len(succ) == 1:
                    successor = succ[0]
                if successor not in succ:
                    reject(successor, "successor", f"one of {', '.join(succ)}", place="successor")
                self._answer = Success(cast(str, successor))
            elif outcome == "retry":
                self._answer = RETRY
            else:
                self._answer = Fault(reason or "reported by operator")
            self._prompt = None
            self._answered.set()
        self.board.log("operator", f"operator reported {outcome}" + (f" -> {successor}" if outcome == "success" else "")
                       + (f": {reason}" if outcome == "fault" and reason else ""))
        self.board.push(prompt=None)

    # -- plan proposals ------------------------------------------------------------------------
    def propose_and_wait(self, proposal, timeout: float | None, on_timeout: str) -> bool | None:
        """Show the planner's proposal; the operator's verdict, or ``None`` on timeout or stop."""
        deadline = None if timeout is None else time.time() + timeout
        p = {"id": uuid.uuid4().hex[:12], "text": proposal.describe(), "detail": proposal.to_dict(),
             "on_timeout": on_timeout, "timeout": timeout, "deadline": deadline}
        with self.board.lock:
            self._decided.clear()
            self._verdict = None
            self._proposal = p
        self.board.log("proposal", f"the planner proposes: {p['text']}")
        self.board.push(proposal=p)
        while not self._decided.wait(0.05):
            if self.stop.is_set() or (deadline is not None and time.time() >= deadline):
                with self.board.lock:
                    if self._decided.is_set():
                        break
                    self._proposal = None
                self.board.log("proposal", "proposal " + ("dropped: stopping" if self.stop.is_set() else "timed out"))
                self.board.push(proposal=None)
                return None
        with self.board.lock:
            return self._verdict

    def answer_proposal(self, proposal_id: str, approve: Any) -> None:
        """Approve (``True``) or decline (``False``) the open proposal."""
        if not isinstance(approve, bool):
            reject(approve, "approve", "true or false", place="approve")
        with self.board.lock:
            p = self._proposal
            if p is None or p["id"] != proposal_id:
                raise InputError("that proposal is no longer open", place="proposal")
            self._verdict = approve
            self._proposal = None
            self._decided.set()
        self.board.log("proposal", f"operator {'approved' if approve else 'declined'}: {p['text']}")
        self.board.push(proposal=None)


class BrowserOperator(OperatorInterface):
    """The console's operator interface: manual modules and proposals wait on the controller's
    :class:`OperatorDesk`; the A_L the operator last set (the slider) is handed to the policy at
    the next subtask; notices go to the run log.

    Parameters
    ----------
    controller : RunController
        The run it answers for.
    """

    def __init__(self, controller: RunController) -> None:
        self.c = controller
        self._last_subtask: str | None = None

    def new_trial(self) -> None:
        self._last_subtask = None

    def perform(self, ctx):
        return self.c.desk.prompt_and_wait(ctx)

    def autonomy_level(self, current, *, maximum, subtask=None):
        first = self._last_subtask is None
        changed = subtask != self._last_subtask
        self._last_subtask = subtask
        want = self.c.pending_level
        if want is None or want == current or not (changed or first):
            return None
        return max(0, min(int(want), maximum))

    def propose(self, proposal, *, timeout):
        """Mixed initiative: show the planner's proposal with Approve / Decline; ``None`` on timeout."""
        on_timeout = getattr(getattr(self.c.executive, "policy", None), "on_timeout", "decline")
        return self.c.desk.propose_and_wait(proposal, timeout, on_timeout)

    def notify(self, kind, message):
        self.c.board.log(kind, message)
