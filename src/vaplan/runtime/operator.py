"""The operator interface: how manual modules ask the human to act and report, how A_L is set
(Alg. 2.1 step 4), how proposals are approved, and how hold / resume / stop arrive (Sec. 4.1.18).

:class:`OperatorInterface` is the abstraction (every method has a do-nothing default);
:class:`TerminalOperator` prompts on a terminal (or any pair of file descriptors: a pty, a pipe);
:class:`ScriptedOperator` answers from lists (simulations and tests). The web console adds a browser one.
"""

from __future__ import annotations

import os
import select
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import IO, TYPE_CHECKING, Any

from vaplan._checks import check_level
from vaplan.errors import InputError
from vaplan.runtime.outcomes import RETRY, Fault, Success

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.runtime.executive import ExecutionContext
    from vaplan.runtime.policies import Proposal

__all__ = ["OperatorInterface", "TerminalOperator", "ScriptedOperator", "COMMANDS", "operator_module"]

#: The control commands an operator can send.
COMMANDS = ("hold", "resume", "stop")


class OperatorInterface:
    """Base class: override what your interface supports.

    The executive calls :meth:`poll` between executions for ``"hold"`` / ``"resume"`` / ``"stop"``;
    while holding it calls :meth:`wait_command`. An interface that receives commands asynchronously
    (another thread, a socket) should call the ``on_command`` callback the executive installs through
    :meth:`attach`, so the robot is told to hold at once.
    """

    on_command: Callable[[str], None] | None = None

    def attach(self, on_command: Callable[[str], None]) -> None:
        self.on_command = on_command

    def perform(self, ctx: ExecutionContext) -> Any:
        """Ask the human to perform ``ctx.subtask`` at ``ctx.node`` and return the reported outcome."""
        raise NotImplementedError(f"{type(self).__name__} cannot ask an operator to act")

    def autonomy_level(self, current: int, *, maximum: int, subtask: str | None = None) -> int | None:
        """A new A_L before a subtask (Alg. 2.1 step 4), or ``None`` to keep ``current``."""
        return None

    def propose(self, proposal: Proposal, *, timeout: float | None) -> bool | None:
        """Approve (``True``) or decline (``False``) a planner proposal; ``None``: no answer in time."""
        return None

    def poll(self) -> str | None:
        """A pending control command or ``None`` (must not block)."""
        return None

    def wait_command(self, timeout: float | None) -> str | None:
        """Block up to ``timeout`` seconds for a control command (used while on hold)."""
        if timeout:
            time.sleep(min(timeout, 0.05))
        return self.poll()

    def notify(self, kind: str, message: str) -> None:
        """Show status (mode indicator, level changes, faults)."""


def operator_module(ctx: ExecutionContext) -> Any:
    """A ready-made manual module: hand the subtask to ``ctx.operator`` and return what they report.

    Parameters
    ----------
    ctx : ExecutionContext
        The execution's context (node, subtask, operator).

    Returns
    -------
    outcome
        What the operator reports (an outcome id, :class:`Retry` or :class:`Fault`).
    """
    return ctx.operator.perform(ctx)


class ScriptedOperator(OperatorInterface):
    """Answers from scripts: ``outcomes`` for :meth:`perform` (outcome objects or node ids; callables
    get the context), ``levels`` for :meth:`autonomy_level` (``None`` entries keep the level),
    ``answers`` for :meth:`propose`, ``commands`` returned one per :meth:`poll`."""

    def __init__(self, *, outcomes: Iterable[Any] = (), levels: Iterable[int | None] = (),
                 answers: Iterable[bool | None] = (), commands: Iterable[str | None] = ()) -> None:
        self.outcomes = deque(outcomes)
        self.levels = deque(levels)
        self.answers = deque(answers)
        self.commands = deque(commands)
        self.proposals: list[Proposal] = []
        self.notes: list[tuple[str, str]] = []

    def perform(self, ctx):
        if not self.outcomes:
            only = ctx.successors
            return Success(only[0]) if len(only) == 1 else Fault("scripted operator has no answer")
        out = self.outcomes.popleft()
        return out(ctx) if callable(out) else out

    def autonomy_level(self, current, *, maximum, subtask=None):
        return self.levels.popleft() if self.levels else None

    def propose(self, proposal, *, timeout):
        self.proposals.append(proposal)
        return self.answers.popleft() if self.answers else None

    def poll(self):
        return self.commands.popleft() if self.commands else None

    def notify(self, kind, message):
        self.notes.append((kind, message))


class _Lines:
    """Line reader on a raw file descriptor with timeouts (select + os.read, own buffer)."""

    def __init__(self, stream: IO[str]) -> None:
        self.stream = stream
        try:
            self.fd: int | None = stream.fileno()
        except (AttributeError, OSError, ValueError):
            self.fd = None
        self.buf = b""
        self.eof = False

    def readline(self, timeout: float | None) -> str | None:
        """One line without its newline; ``None`` on timeout; ``""``-terminated EOF raises EOFError."""
        if self.fd is None:
            line = self.stream.readline()
            if not line:
                raise EOFError
            return line.rstrip("\r\n")
        deadline = None if timeout is None else time.monotonic() + timeout
        while b"\n" not in self.buf:
            if self.eof:
                if self.buf:
                    rest, self.buf = self.buf, b""
                    return rest.decode(errors="replace").rstrip("\r")
                raise EOFError
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _, _ = select.select([self.fd], [], [], wait)
            if not ready:
                return None
            chunk = os.read(self.fd, 4096)
            if not chunk:
                self.eof = True
            self.buf += chunk
        raw, self.buf = self.buf.split(b"\n", 1)
        return raw.decode(errors="replace").rstrip("\r")

    def unread(self, line: str) -> None:
        """Put a line back: an answer typed ahead belongs to the next prompt."""
        self.buf = line.encode() + b"\n" + self.buf


class TerminalOperator(OperatorInterface):
    """Prompts on a terminal.

    At a :meth:`perform` prompt the operator types ``ok`` (or Enter) when the subtask is done (with the
    successor's name or number when there are several), ``retry`` for a soft error, ``fault REASON``
    for a hard fault, or ``hold`` / ``resume`` / ``stop``. Between subtasks typed commands are picked
    up by :meth:`poll`. With ``ask_level=True`` the operator is asked for A_L before each subtask
    (Alg. 2.1 step 4; Enter keeps it).

    Parameters
    ----------
    input, output : text streams
        Defaults: ``sys.stdin`` / ``sys.stdout``. Timeouts need ``input`` to have a real file
        descriptor (a terminal, pty or pipe).
    """

    def __init__(self, input: IO[str] | None = None, output: IO[str] | None = None, *, ask_level: bool = False) -> None:
        self.input = input if input is not None else sys.stdin
        self.output = output if output is not None else sys.stdout
        self.ask_level = ask_level
        self._lines = _Lines(self.input)
        self._pending: deque[str] = deque()

    def _say(self, text: str, *, end: str = "\n") -> None:
        self.output.write(text + end)
        self.output.flush()

    def _command(self, word: str) -> None:
        if self.on_command is not None:
            self.on_command(word)
        else:
            self._pending.append(word)

    def _ask(self, prompt: str, timeout: float | None = None) -> str | None:
        self._say(prompt, end="")
        try:
            line = self._lines.readline(timeout)
        except EOFError:
            self._say("")
            return "stop"
        return None if line is None else line.strip()

    def perform(self, ctx):
        succ = list(ctx.successors)
        where = f"{ctx.subtask or ctx.node}" + (f" ({ctx.description})" if ctx.description else "")
        self._say(f"[manual] {where} at node {ctx.node}: perform it, then report.")
        if len(succ) > 1:
            self._say("  successors: " + ", ".join(f"{i + 1}={s}" for i, s in enumerate(succ)))
        while True:
            answer = self._ask("  ok [successor] | retry | fault REASON | hold | stop > ")
            if answer is None:
                continue
            word, _, rest = answer.partition(" ")
            word = word.lower()
            rest = rest.strip()
            if word in ("", "ok", "s", "success", "done"):
                if not rest and len(succ) == 1:
                    return Success(succ[0])
                pick = rest
                if pick.isdigit() and 1 <= int(pick) <= len(succ):
                    pick = succ[int(pick) - 1]
                if pick in succ:
                    return Success(pick)
                self._say(f"  which successor? one of {', '.join(succ)}")
            elif word in ("r", "retry"):
                return RETRY
            elif word in ("f", "fault"):
                return Fault(rest or "reported by operator")
            elif word == "hold":
                self._command("hold")
                self._say("  holding; type resume (then report) or stop")
            elif word == "resume":
                self._command("resume")
            elif word == "stop":
                self._command("stop")
                return Fault("stopped by operator")
            else:
                self._say(f"  not understood: {answer!r}")

    def autonomy_level(self, current, *, maximum, subtask=None):
        if not self.ask_level:
            return None
        while True:
            answer = self._ask(f"A_L for {subtask or 'next subtask'} [{current}] (0-{maximum}, Enter keeps) > ")
            if not answer:
                return None
            if answer in COMMANDS:
                self._command(answer)
                if answer == "stop":
                    return None
                continue
            try:
                return check_level(int(answer) if answer.isascii() and answer.isdigit() else answer, maximum, name="A_L")
            except InputError as exc:
                self._say(f"  {exc}")

    def propose(self, proposal, *, timeout):
        self._say(f"[planner] proposes: {proposal.describe()}")
        limit = "" if timeout is None else f" ({timeout:g} s)"
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            answer = self._ask(f"  approve? [y/n]{limit} > ", left)
            if answer is None:
                self._say("")
                return None
            if answer.lower() in ("y", "yes"):
                return True
            if answer.lower() in ("n", "no"):
                return False
            if answer in COMMANDS:
                self._command(answer)

    def poll(self):
        if self._pending:
            return self._pending.popleft()
        if self._lines.fd is None:
            return None
        try:
            line = self._lines.readline(0.0)
        except EOFError:
            return None
        if line is None:
            return None
        word = line.strip().lower()
        if word in COMMANDS:
            return word
        self._lines.unread(line)
        return None

    def wait_command(self, timeout):
        if self._pending:
            return self._pending.popleft()
        if self._lines.fd is None:
            return "resume"  # nothing can arrive on a non-selectable stream
        try:
            line = self._lines.readline(timeout)
        except EOFError:
            return "stop"
        word = (line or "").strip().lower()
        if word in COMMANDS:
            return word
        if word:
            self._say("  on hold: type resume or stop")
        return None

    def notify(self, kind, message):
        self._say(f"[{kind}] {message}")
