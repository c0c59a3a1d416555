"""The console's Study page (``vaplan serve --study DIR``): an experimenter runs a study's sessions.

The page (``GET /study/``) signs an operator in (their pseudonymous id and, when the protocol requires
it, the consent box), shows their place in the protocol (phase, plan, trial k of n, what comes next;
the fit's levels before validation starts) and starts each trial on the protocol's cell with the
right plan (:func:`vaplan.study.run.run_slot`, in a worker thread; one trial at a time). Manual
modules: on a MuJoCo cell they go to the cell's teleop widget (served under ``/cell/`` as with
``--cell``, shown in the page while a trial runs); on ``cell: sampled`` the page asks the person to
do the subtask and to say how it went (a button per successor, or *failed*), timed by the wall
clock; on ``cell: ros1`` each trial is sent to the robot's executive node
(:mod:`vaplan.web.studyros`) and its manual prompts are answered the same way. The questionnaires a block owes (NASA-TLX, the protocol's Likert items) are asked before the
operator's next trial.

A server that dies mid-trial loses nothing: on start every attempt left ``running`` is marked
``interrupted``, and the operator's next trial is that slot again. One server runs a study at a time
(:class:`vaplan.study.session.ServeLock`, taken before anything is marked; a killed server's lock
is taken over).

JSON API under ``/study/api``: ``GET state``, ``POST signin {operator, consent}``, ``POST start``,
``POST manual {result: "success"|"failure", to?}``, ``POST answer {form, values}``, ``POST stop``.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

from vaplan._checks import check_choice
from vaplan.errors import InputError

__all__ = ["STUDY_PREFIX", "StudyDesk", "PersonModules", "study_setup"]

STUDY_PREFIX = "/study"
_MUJOCO = ("uncluttered", "cluttered", "disinfection")


class PersonModules:
    """The sampled cell with a person: autonomous modules drawn from the task file's numbers
    (:class:`vaplan.sim.SimulatedModules`), manual ones asked on the Study page.

    Parameters
    ----------
    task : Task
        The protocol's task (the simulated world).
    desk : StudyDesk
        Where the manual prompts go.
    seed : int
        The simulated modules' seed.
    """

    answers_manual = True

    def __init__(self, task, desk: StudyDesk, *, seed: int = 0) -> None:
        from vaplan.sim import SimulatedModules

        self.inner = SimulatedModules(task, seed=seed)
        self.desk = desk

    def module_for(self, node: str, mode: str):
        """The executive's module: the simulated one, or the person's for a manual mode."""
        if mode != "manual":
            return self.inner.module_for(node, mode)
        return self.desk.ask


class StudyDesk:
    """The Study page's server state: the open study, the signed-in operator, the running trial.

    Parameters
    ----------
    directory : str
        The study directory.
    modules : callable, optional
        ``modules(desk) -> module provider`` (default: :class:`PersonModules` on ``sampled``, the
        cell's live modules on a MuJoCo cell, set by :func:`study_setup`).
    """

    def __init__(self, directory: str, modules=None) -> None:
        from vaplan.study import open_study
        from vaplan.study.session import ServeLock

        self.study = open_study(directory)
        try:  # before anything is marked: a second server must not touch the first one's trial
            self.serve_lock = ServeLock(directory)
        except InputError:
            self.study.close()
            raise
        self.lock = threading.RLock()
        self.interrupted_on_start = self.study.interrupt_running()
        self.modules_factory = modules or (lambda desk: PersonModules(desk.study.protocol.task, desk,
                                                                      seed=desk.study.protocol.seed))
        self.operator: str | None = None
        self.thread: threading.Thread | None = None
        self.running: dict | None = None
        self.last: dict | None = None
        self.error: str | None = None
        self.executive: Any = None
        self.modules: Any = None
        self.prompt: dict | None = None
        self.runner: Any = None  # a RosSlotRunner on a ROS 1 protocol (study_setup)
        self.condition: str | None = None  # the condition of the trial started last
        self._answer: tuple[str, str | None] | None = None
        self._cv = threading.Condition(self.lock)

    # -- the person's manual module (sampled cell) ----------------------------------------------------
    def ask(self, ctx):
        """A manual module: show the prompt, wait for the page's answer (or a stop)."""
        from vaplan.runtime.outcomes import Fault, Success

        with self._cv:
            self._answer = None
            self.prompt = {"trial": ctx.trial_id, "node": ctx.node, "subtask": ctx.subtask,
                           "description": ctx.description, "successors": list(ctx.successors), "since": time.time()}
            while self._answer is None:
                self._cv.wait(0.2)
            result, to = self._answer
            self.prompt = None
        if result == "success":
            succ = list(ctx.successors)
            return Success(to if to in succ else succ[0])
        return Fault("the operator reported a failure" if result == "failure" else "stopped by operator")

    def answer_manual(self, result: str, to: str | None = None) -> None:
        """The page's answer to the manual prompt."""
        check_choice(result, "", ("success", "failure"), place="result")
        with self._cv:
            if self.prompt is None:
                raise InputError("no manual subtask is waiting", place="manual")
            self._answer = (result, to)
            self._cv.notify_all()

    # -- the robot's manual prompts (ROS 1: vaplan.web.studyros) --------------------------------------
    def show_prompt(self, prompt: dict) -> None:
        """Show ``prompt`` (the robot's executive asks the person), unless one is up already."""
        with self._cv:
            if self.prompt is None:
                self._answer = None
                self.prompt = prompt

    def take_answer(self) -> tuple[str, str | None] | None:
        """The person's answer to the prompt shown, once (None: none yet)."""
        with self._cv:
            got, self._answer = self._answer, None
            return got

    def clear_prompt(self) -> None:
        """Take the prompt down."""
        with self._cv:
            self.prompt = None

    # -- sessions ----------------------------------------------------------------------------------
    def sign_in(self, operator: str, consent: bool) -> None:
        """Sign ``operator`` in (refused while a trial runs)."""
        with self.lock:
            if self.running is not None:
                raise InputError("a trial is running", place="signin")
            self.study.sign_in(operator, consent=consent)
            self.operator = operator
            self.last = None

    def start(self) -> dict:
        """Start the signed-in operator's next trial in a worker thread; its slot."""
        from vaplan.study.run import run_slot

        with self.lock:
            if self.operator is None:
                raise InputError("sign an operator in first", place="start")
            if self.running is not None:
                raise InputError("a trial is running", place="start")
            nxt = self.study.next_trial(self.operator)
            if nxt.slot is None:
                raise InputError(nxt.waiting or (f"answer {', '.join(nxt.questionnaires)} first" if nxt.questionnaires
                                                 else "the operator is done"), place="start")
            slot = nxt.slot
            self.condition = slot.condition
            mods = None if self.runner is not None else self.modules_factory(self)
            self.modules = mods
            self.running = slot.to_dict()
            self.error = None

        def keep(ex):
            self.executive = ex

        def work():
            from vaplan.runtime import open_recorder
            from vaplan.study.session import STORE

            rec = None
            try:  # the recorder is opened in the thread that records (its SQLite connections are this thread's)
                if self.runner is not None:  # the robot's executive records into the study's store
                    res = self.runner.run(slot, self)
                else:
                    rec = open_recorder(self.study.path(STORE), durability="trial")
                    res = run_slot(self.study, slot, mods, rec, stop=keep)
                with self.lock:
                    self.last = {**slot.to_dict(), **res}
            except Exception as exc:  # shown on the page; the attempt is marked interrupted
                with self.lock:
                    self.error = f"{type(exc).__name__}: {exc}"
            finally:
                if rec is not None:
                    rec.close()
                with self.lock:
                    self.running = None
                    self.executive = None

        self.thread = threading.Thread(target=work, name="vaplan-study-trial", daemon=True)
        self.thread.start()
        return slot.to_dict()

    def stop(self) -> None:
        """Stop the running trial (its attempt is marked interrupted)."""
        with self._cv:
            ex, mods = self.executive, self.modules
            if self.prompt is not None:
                self._answer = ("stop", None)
                self._cv.notify_all()
        if self.runner is not None and self.running is not None:
            self.runner.stop()
        if ex is not None:
            ex.stop()
        cancel = getattr(mods, "cancel", None)  # a manual subtask waiting in the teleop widget
        if ex is not None and cancel is not None:
            cancel()

    def answer_form(self, form: str, values: dict) -> None:
        """Store the signed-in operator's answers to the form their last block owes."""
        with self.lock:
            if self.operator is None:
                raise InputError("sign an operator in first", place="answer")
            nxt = self.study.next_trial(self.operator)
            if form not in nxt.questionnaires or nxt.block is None:
                raise InputError(f"no {form} form is owed now", place="answer")
            self.study.answer(self.operator, nxt.block, form, values)

    def state(self) -> dict:
        """The page's snapshot."""
        from vaplan.study.questionnaires import TLX_LABELS, form_items

        with self.lock:
            st = self.study
            proto = st.protocol
            out: dict[str, Any] = {"operators": list(proto.operators), "consent_required": proto.consent,
                                   "cell": proto.cell, "operator": self.operator, "running": self.running,
                                   "last": self.last, "error": self.error, "prompt": self.prompt,
                                   "status": st.status(), "teleop": proto.cell in _MUJOCO,
                                   "interrupted_on_start": self.interrupted_on_start}
            if self.operator is not None:
                nxt = st.next_trial(self.operator)
                slots = st.slots[self.operator]
                done = st.done()
                out["done"] = sum(s.trial_id in done for s in slots)
                out["planned"] = len(slots)
                out["waiting"] = nxt.waiting
                out["owed"] = list(nxt.questionnaires)
                out["block"] = nxt.block
                out["forms"] = {f: [{"item": i, "text": t, "low": lo, "high": hi,
                                     "ends": list(TLX_LABELS[i][1:]) if f == "nasa-tlx" else [str(lo), str(hi)]}
                                    for i, t, lo, hi in form_items(proto, f)] for f in nxt.questionnaires}
                if nxt.slot is not None:
                    s = nxt.slot
                    phase = [x for x in slots if x.phase == s.phase]
                    later = next((x for x in slots if x.seq > s.seq), None)
                    before = next((x for x in reversed(slots) if x.seq < s.seq), None)
                    brk = (before is not None and before.phase != s.phase
                           and next(p for p in proto.phases if p.name == before.phase).break_after)
                    out["break"] = f"a break after the {before.phase} phase" if brk and before else None
                    out["next"] = {**s.to_dict(), "of_phase": len(phase), "in_phase": phase.index(s) + 1,
                                   "autonomous": None, "then": None if later is None else
                                   f"{later.phase} {later.plan} trial {later.trial_index}"}
                    if s.phase == "validation":
                        f = st.fit_for(self.operator, s.condition)
                        out["fit"] = f and {"levels": f["levels"], "optimal_level": f["optimal_level"],
                                            "trials": f["trials"], "rule": proto.fit}
                        if f:
                            out["next"]["autonomous"] = f["levels"][s.level]["autonomous"]
                    else:
                        out["next"]["autonomous"] = list(proto.plans[s.plan])
                else:
                    out["next"] = None
            return out

    def close(self) -> None:
        """Stop a running trial and close the ledger."""
        self.stop()
        if self.thread is not None:
            self.thread.join(timeout=10)
        self.study.close()
        self.serve_lock.release()


def study_setup(directory: str | os.PathLike, *, cell_router: bool = True) -> dict[str, Any]:
    """What :func:`vaplan.web.create_app` needs for ``--study``: the desk, the Study router (mounted at
    :data:`STUDY_PREFIX`) and, on a MuJoCo cell, the teleop router (at ``/cell``) and its session.

    Parameters
    ----------
    directory : path
        The study directory.
    cell_router : bool, default True
        Set up the cell's teleop session on a MuJoCo cell.

    Returns
    -------
    dict
        ``desk``, ``router``, ``cell_router`` (or None), ``session`` (or None).
    """
    from vaplan.web.routers.study import router

    d = os.fspath(directory)
    desk = StudyDesk(d)
    proto = desk.study.protocol
    out: dict[str, Any] = {"desk": desk, "router": router(desk), "cell_router": None, "session": None}
    if proto.cell == "ros1":
        from vaplan.web.rosview import RosLink
        from vaplan.web.studyros import RosSlotRunner

        desk.runner = RosSlotRunner(desk.study, RosLink(node="vaplan_study"))
    if proto.cell in _MUJOCO and cell_router:
        from vaplan.web.cellview import LiveCellModules, cell_setup

        parts = cell_setup(proto.cell, seed=proto.seed)
        session = parts["session"]
        desk.modules_factory = lambda d: LiveCellModules(session, condition=proto.cell_of(d.condition or proto.condition),
                                                         seed=proto.seed)
        out.update(cell_router=parts["router"], session=session)
    return out
