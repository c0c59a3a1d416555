"""The module provider every simulated cell is: one world per trial, its modules, its judge.

:class:`CellProvider` is a module provider for :class:`vaplan.runtime.Executive` (``modules=``).
A cell subclasses it with what is its own and nothing else:

- :meth:`~CellProvider.new_trial`: the trial's world (a new random layout per ``trial_id``, or
  ``scenes(trial_id)``) in a :class:`TrialState`;
- :meth:`~CellProvider.autonomous_module` and :meth:`~CellProvider.manual_module`: the subtask's
  module on that world, returning a *verdict* -- ``"ok"``, ``"retry"`` (an operator's
  re-attempt) or a fault's reason -- or ``(verdict, seconds)`` with time the world's clock did not
  see (image processing, an operator's decisions);
- :meth:`~CellProvider.judge`: after the module, the fault it caused from the simulator's ground
  truth (the only reader of it), or ``None``.

The base owns the rest, the same for every cell: the trial world's lifecycle (built at the
trial's first module, closed when the next trial starts, its rendered frames and simulated seconds
counted), the seeds (layouts from ``(seed, trial_id)``, every execution's noise from ``(seed,
trial_id, node, mode, retry, attempt, visit)``: :func:`~vaplan.sim.seed_of`), the simulated
operators (``operators`` by ``ctx.operator_id``, at their ``ctx.trial_index``), the verdict ->
:class:`~vaplan.runtime.Success` / :class:`~vaplan.runtime.Retry` /
:class:`~vaplan.runtime.Fault` tail (a module's own fault, else the judge's, else a re-attempt,
else the successor), recovery modules (``provides_recovery``: :meth:`~CellProvider.recovery` runs
after a fault the task graph sends somewhere) and the live hook: with ``live=session`` a person
does the manual modules in a teleop session (:class:`LiveSession`), every module, judge and recovery
runs holding the session's lock (the HUD renders the same physics from another thread) and the
session shows each trial's world.

Every duration is simulated seconds: the world's clock across the module plus the seconds the
module reports.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from vaplan.runtime.outcomes import Fault, Retry, Success
from vaplan.sim.operator_model import OperatorModel
from vaplan.sim.seeds import seed_of

__all__ = ["CellProvider", "TrialState", "LiveSession", "Verdict"]

#: What a cell's module returns: a verdict (``"ok"``, ``"retry"`` or a fault's reason), or the
#: verdict and the seconds the world's clock did not see.
Verdict = str | tuple[str, float]


@dataclass
class TrialState:
    """What persists between the modules of one trial; a cell subclasses it with its own fields.

    Attributes
    ----------
    trial_id : str
        The trial's id.
    cell : object
        The trial's world: ``time`` (simulated seconds), ``collisions`` (a list the module's
        contacts go to), ``frames_rendered``, ``hold()`` and ``close()``.
    """

    trial_id: str
    cell: Any


class LiveSession(Protocol):
    """A teleop session a person does a cell's manual modules in (``CellProvider(live=...)``).

    ``lock`` guards the world against the HUD's thread; ``attach`` shows a trial's world (and hands
    it over for a manual subtask); ``perform`` waits, not holding ``lock``, until the person ends
    the subtask and returns its verdict and extra seconds; ``clear_cancel`` forgets a stop of an
    earlier run.
    """

    lock: Any

    def attach(self, state: Any, *, subtask: str | None, autonomous: bool) -> None: ...

    def perform(self, state: Any, subtask: str, *, timeout: float | None = None) -> tuple[str, float]: ...

    def clear_cancel(self) -> None: ...


class CellProvider:
    """Base of a simulated cell's module provider (see the module docstring).

    Parameters
    ----------
    seed : int, default 0
        Layouts, sensor noise and operator noise derive from it and the trial's id.
    operators : mapping of str to OperatorModel, optional
        The simulated operators by ``ctx.operator_id`` (:attr:`default_operator` otherwise).
    scenes : callable, optional
        ``scenes(trial_id)``: the trial's layout instead of a random one (tests, paired trials).
    width, height : int, default 320, 240
        Camera resolution.
    live : LiveSession, optional
        A person does the manual modules in this teleop session.
    live_timeout : float or None, default 600.0
        Seconds a manual subtask waits for the person (then a fault).
    """

    #: The executive asks for recovery modules (:meth:`recover`) after a fault the task graph
    #: sends somewhere: their simulated time is the measured recovery cost.
    provides_recovery: bool = False
    #: The simulated operator of a trial without a known ``operator_id``.
    default_operator: OperatorModel = OperatorModel("default")

    def __init__(self, *, seed: int = 0, operators: Mapping[str, OperatorModel] | None = None,
                 scenes: Callable[[str], Any] | None = None, width: int = 320, height: int = 240,
                 live: LiveSession | None = None, live_timeout: float | None = 600.0) -> None:
        self.seed = seed
        self.operators = dict(operators or {})
        self.scenes = scenes
        self.width, self.height = width, height
        self.live = live
        self.live_timeout = live_timeout
        self.state: TrialState | None = None
        self.frames = 0
        self.sim_seconds = 0.0
        if live is not None:
            live.clear_cancel()  # a new run: a stop of the last one is not for this one

    # -- what a cell defines ------------------------------------------------------------------
    def new_trial(self, trial_id: str) -> TrialState:
        """The state of a new trial ``trial_id``, its world laid out (:meth:`layout_seed`).

        Parameters
        ----------
        trial_id : str
            The trial's id.

        Returns
        -------
        TrialState
        """
        raise NotImplementedError

    def autonomous_module(self, st: TrialState, ctx, rng: np.random.Generator) -> Verdict:
        """Run the robot's module of ``ctx.subtask`` on ``st``'s world.

        Parameters
        ----------
        st : TrialState
            The trial.
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        rng : numpy.random.Generator
            This execution's noise.

        Returns
        -------
        str or tuple of (str, float)
            The verdict, optionally with the seconds the world's clock did not see.
        """
        raise NotImplementedError

    def manual_module(self, st: TrialState, ctx, rng: np.random.Generator, operator: OperatorModel) -> Verdict:
        """Run the simulated operator's module of ``ctx.subtask`` on ``st``'s world.

        Parameters
        ----------
        st : TrialState
            The trial.
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        rng : numpy.random.Generator
            This execution's noise.
        operator : OperatorModel
            The operator at this trial of theirs.

        Returns
        -------
        str or tuple of (str, float)
        """
        raise NotImplementedError

    def judge(self, st: TrialState, subtask: str) -> str | None:
        """The fault subtask ``subtask``, just run, caused (from the simulator's ground truth), or None.

        Parameters
        ----------
        st : TrialState
            The trial.
        subtask : str
            The subtask just run.

        Returns
        -------
        str or None
        """
        raise NotImplementedError

    def dispatch(self, ctx, mode: str):
        """A step that is no module (a fixed step, a zero-time dispatch): its outcome, or None for a
        module. The default: fixed steps go to their first successor at no cost.

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        mode : str
            Its mode.

        Returns
        -------
        Success or None
        """
        if ctx.task.nodes[ctx.node].kind == "fixed" or mode == "fixed":
            return Success(ctx.successors[0], 0.0)
        return None

    def settle(self, st: TrialState) -> None:
        """After a module: the robot stops (before the judge looks).

        Parameters
        ----------
        st : TrialState
            The trial.
        """
        st.cell.hold()

    def record(self, ctx, st: TrialState, t0: float, extra: float) -> None:
        """After a module: what the cell keeps of it (the module ran from world time ``t0``; ``extra``
        seconds besides).

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        st : TrialState
            The trial.
        t0 : float
            The world's clock when the module started.
        extra : float
            The seconds the module reported besides.
        """

    def successor(self, ctx, st: TrialState) -> str:
        """The outcome a successful module reached (default: the first).

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        st : TrialState
            The trial.

        Returns
        -------
        str
        """
        return ctx.successors[0]

    def recovery(self, ctx, st: TrialState):
        """The recovery after a fault at ``ctx.node`` (cells with ``provides_recovery``).

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        st : TrialState
            The trial.

        Returns
        -------
        Success
            The node the process continues at, and the recovery's seconds.
        """
        raise NotImplementedError

    def live_manual(self, st: TrialState, ctx, rng: np.random.Generator) -> Verdict:
        """A manual module done by the person in the live session (called without its lock).

        Parameters
        ----------
        st : TrialState
            The trial.
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        rng : numpy.random.Generator
            This execution's noise.

        Returns
        -------
        str or tuple of (str, float)
        """
        assert self.live is not None
        return self.live.perform(st, ctx.subtask, timeout=self.live_timeout)

    def noise_parts(self, ctx, mode: str) -> tuple:
        """What an execution's noise seed depends on besides the provider's seed.

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        mode : str
            Its mode.

        Returns
        -------
        tuple
        """
        return (ctx.trial_id, ctx.node, mode, ctx.retry, ctx.attempt, getattr(ctx, "visit", 0))

    # -- what the framework does --------------------------------------------------------------
    def layout_seed(self, key: str) -> int:
        """The seed of trial ``key``'s random layout.

        Parameters
        ----------
        key : str
            The trial's id (or what paired trials share).

        Returns
        -------
        int
            In ``[0, 2**31)``.
        """
        return seed_of(self.seed, key) % 2**31

    def trial(self, ctx) -> TrialState:
        """The state of ``ctx``'s trial, built at its first module (a new trial finishes the last).

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            An execution of the trial.

        Returns
        -------
        TrialState
        """
        st = self.state
        if st is None or st.trial_id != ctx.trial_id:
            if st is not None:
                self.finish(st)
            st = self.state = self.new_trial(ctx.trial_id)
        return st

    def cell(self, ctx):
        """The world of ``ctx``'s trial (:meth:`trial`).

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            An execution of the trial.

        Returns
        -------
        object
        """
        return self.trial(ctx).cell

    def finish(self, st: TrialState) -> None:
        """Count the trial's rendered frames and simulated seconds and close its world.

        Parameters
        ----------
        st : TrialState
            The trial that ended.
        """
        self.frames += st.cell.frames_rendered
        self.sim_seconds += st.cell.time
        st.cell.close()

    def close(self) -> None:
        """Finish the last trial."""
        if self.state is not None:
            self.finish(self.state)
            self.state = None

    def operator(self, ctx) -> OperatorModel:
        """The simulated operator of ``ctx`` at their ``ctx.trial_index``.

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The execution.

        Returns
        -------
        OperatorModel
        """
        return self.operators.get(ctx.operator_id, self.default_operator).at_trial(ctx.trial_index)

    @contextmanager
    def locked(self) -> Iterator[None]:
        """Hold the live session's lock (nothing without a session)."""
        lock = self.live.lock if self.live is not None else nullcontext()
        with lock:
            yield

    def module_for(self, node: str, mode: str):
        """The executive's module for ``node`` in ``mode`` (a recovery module: :meth:`recover`).

        Parameters
        ----------
        node : str
            The node.
        mode : str
            ``autonomous``, ``manual``, ``fixed`` or ``recovery``.

        Returns
        -------
        callable or None
        """
        if mode == "recovery":
            return self.recover if self.provides_recovery else None

        def run(ctx, _mode=mode):
            return self.execute(ctx, _mode)

        return run

    def recover(self, ctx):
        """The recovery module: :meth:`recovery` on the trial (shown in the live session).

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The faulted execution's context.

        Returns
        -------
        Success
        """
        with self.locked():
            st = self.trial(ctx)
            if self.live is not None:
                self.live.attach(st, subtask=None, autonomous=True)
            return self.recovery(ctx, st)

    def execute(self, ctx, mode: str):
        """Run the module of ``ctx.node`` in ``mode`` on the trial's world and judge it.

        Parameters
        ----------
        ctx : vaplan.runtime.ExecutionContext
            The execution.
        mode : str
            Its mode.

        Returns
        -------
        Success, Retry or Fault
        """
        with self.locked():
            done = self.dispatch(ctx, mode)
            if done is not None:
                return done
            st = self.trial(ctx)
            if self.live is not None:
                self.live.attach(st, subtask=ctx.subtask, autonomous=mode != "manual")
            rng = np.random.default_rng(seed_of(self.seed, *self.noise_parts(ctx, mode)))
            t0 = st.cell.time
            st.cell.collisions.clear()
            if mode != "manual":
                out = self.autonomous_module(st, ctx, rng)
        if mode == "manual":
            if self.live is not None:
                out = self.live_manual(st, ctx, rng)
            else:
                out = self.manual_module(st, ctx, rng, self.operator(ctx))
        with self.locked():
            return self._outcome(ctx, st, out, t0)

    def _outcome(self, ctx, st: TrialState, out, t0: float):
        verdict, extra = out if isinstance(out, tuple) else (out, 0.0)
        self.settle(st)
        dur = st.cell.time - t0 + extra
        self.record(ctx, st, t0, extra)
        if isinstance(verdict, str) and verdict not in ("ok", "retry"):
            return Fault(verdict, dur)
        hard = self.judge(st, ctx.subtask)
        if hard is not None:
            return Fault(hard, dur)
        if verdict == "retry":
            return Retry("operator re-attempt", dur)
        return Success(self.successor(ctx, st), dur)

