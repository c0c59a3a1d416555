"""Subtasks P1-P5 (thesis section 6.1) as executive modules acting on the MuJoCo cell.

:class:`CellModules` is a module provider for :class:`vaplan.runtime.Executive` (``modules=``): it
owns one :class:`~vaplan.sim.cell.world.Cell` per trial (a new random layout whenever
``ctx.trial_id`` changes) and returns, for each node and mode,

- **autonomous** modules (:mod:`vaplan.sim.cell.autonomous`) built on the robot's perception
  (:mod:`vaplan.sim.cell.perception`: :func:`vaplan.vision.detect`, the Ch. 2
  :class:`~vaplan.vision.HistogramRecogniser`, :func:`~vaplan.vision.plane_distance`) and the
  sliding-mode controller (:class:`vaplan.control.BinPickingController`, Eq. 4.10-4.14);
- **manual** modules (:mod:`vaplan.sim.cell.manual`) driven by a simulated operator
  (:mod:`vaplan.sim.cell.operators`) who looks at the HUD image and moves the joystick -- the same
  :meth:`Cell.command` interface a live operator uses -- or by a live operator (``live=``);
- the fixed steps (start, the order choice) as zero-time successors.

Every module reports its duration in *simulated* seconds. After it, the simulator's outcome
detector (:mod:`vaplan.sim.cell.outcomes`, the only reader of ground truth) turns what physically
happened into the result: hard faults (collision with the table or a non-target, target lost from
view, wrong object, failed grasp, drop) end the module with :class:`~vaplan.runtime.Fault`;
operator re-attempts are :class:`~vaplan.runtime.Retry` (soft errors).
"""

from __future__ import annotations

import numpy as np

from vaplan.runtime.outcomes import Fault, Retry, Success
from vaplan.sim.cell import outcomes as judge
from vaplan.sim.cell.autonomous import (
    AUTONOMOUS,
    MODULE_TIMEOUT,
    PERCEPTION_PERIOD,
    PROCESSING_TIME,
)
from vaplan.sim.cell.manual import MANUAL, nearest_to_centre, select_at
from vaplan.sim.cell.operators import OperatorModel
from vaplan.sim.cell.perception import RobotPerception, recogniser
from vaplan.sim.cell.state import Estimate, TrialState, seed_of
from vaplan.sim.cell.world import Cell, CellScene, generate_cell_scene

__all__ = ["CellModules", "TrialState", "Estimate", "PERCEPTION_PERIOD", "PROCESSING_TIME", "MODULE_TIMEOUT",
           "recogniser"]


class CellModules:
    """Module provider running the picking cell (see the module docstring).

    Parameters
    ----------
    condition : "uncluttered" | "cluttered"
    seed : int
        Layouts, sensor noise and operator noise derive from ``(seed, trial_id)``, so a trial is
        reproducible whatever else ran before it.
    operators : mapping name -> OperatorModel
        The simulated operators, looked up by ``ctx.operator_id`` (a default operator otherwise).
    width, height : camera resolution.
    scenes : callable, optional
        ``scenes(trial_id) -> CellScene`` overriding the random layouts (tests).
    """

    def __init__(self, condition: str = "uncluttered", *, seed: int = 0,
                 operators: dict[str, OperatorModel] | None = None, width: int = 320, height: int = 240,
                 scenes=None, live=None, live_timeout: float | None = 600.0) -> None:
        self.condition = condition
        self.seed = seed
        self.operators = dict(operators or {})
        self.default_operator = OperatorModel("default")
        self.width, self.height = width, height
        self.scenes = scenes
        self.live = live
        self.live_timeout = live_timeout
        self.state: TrialState | None = None
        self.eyes = RobotPerception(width, height)
        self.frames = 0
        self.sim_seconds = 0.0

    # -- provider ---------------------------------------------------------------------------
    def module_for(self, node: str, mode: str):
        def run(ctx, _mode=mode):
            return self.execute(ctx, _mode)

        return run

    def _state(self, ctx) -> TrialState:
        st = self.state
        if st is None or st.trial_id != ctx.trial_id:
            if st is not None:
                self._finish(st)
            sc: CellScene = (self.scenes(ctx.trial_id) if self.scenes is not None else
                             generate_cell_scene(self.condition, seed=seed_of(self.seed, ctx.trial_id) % 2**31))
            st = self.state = TrialState(ctx.trial_id, Cell(sc, width=self.width, height=self.height))
        return st

    def _finish(self, st: TrialState) -> None:
        self.frames += st.cell.frames_rendered
        self.sim_seconds += st.cell.time
        st.cell.close()

    def close(self) -> None:
        if self.state is not None:
            self._finish(self.state)
            self.state = None

    def execute(self, ctx, mode: str):
        """Run the module for ``ctx.node`` in ``mode`` on this trial's cell."""
        node = ctx.task.nodes[ctx.node]
        if node.kind == "fixed" or mode == "fixed":
            if ctx.node == ctx.task.start:
                self._state(ctx)  # a fresh layout for the trial
            return Success(ctx.successors[0], 0.0)
        st = self._state(ctx)
        sub = ctx.subtask
        rng = np.random.default_rng(seed_of(self.seed, ctx.trial_id, ctx.node, mode, ctx.retry, ctx.attempt))
        # P1 autonomous needs a selected target: dispatch to P3 first (section 6.1)
        if sub == "P1" and mode == "autonomous" and st.estimate is None:
            nxt = [s for s in ctx.successors if ctx.task.nodes[s].subtask == "P3"]
            if nxt:
                return Success(nxt[0], 0.0)
        t0 = st.cell.time
        st.cell.collisions.clear()
        live = self.live
        if live is not None:
            live.attach(st, subtask=sub, autonomous=mode == "autonomous")
        if mode == "autonomous" and live is not None:
            with live.lock:
                out = AUTONOMOUS[sub](self, st, ctx, rng)
        elif mode == "autonomous":
            out = AUTONOMOUS[sub](self, st, ctx, rng)
        elif live is not None:
            out = self._live_manual(st, sub, rng)
        else:
            op = self.operators.get(ctx.operator_id, self.default_operator).at_trial(ctx.trial_index)
            out = MANUAL[sub](self, st, ctx, rng, op)
        processing = out[1] if isinstance(out, tuple) else 0.0
        dur = st.cell.time - t0 + processing
        # the trial's simulated clock around the module: trials.db shows that the durations cover it
        ctx.features.update(clock=[round(st.clock0 + t0, 4), round(st.clock0 + st.cell.time, 4)],
                            processing=processing)
        verdict = out[0] if isinstance(out, tuple) else out
        st.cell.hold()
        if isinstance(verdict, str) and verdict not in ("ok", "retry"):
            return Fault(verdict, dur)
        hard = judge.check(st, sub)
        if hard is not None:
            return Fault(hard, dur)
        if verdict == "retry":
            return Retry("operator re-attempt", dur)
        return Success(ctx.successors[0], dur)

    def _live_manual(self, st: TrialState, sub: str, rng):
        """A manual subtask done by the live operator in the teleop session."""
        if sub == "P3":
            ans, click = self.live.wait_manual(self.live_timeout)
            if ans != "ok" or click is None:
                return ans if ans != "ok" else "no click"
            with self.live.lock:
                return select_at(self, st, rng, click)
        ans, _ = self.live.wait_manual(self.live_timeout)
        if sub == "P1" and st.target is None:
            # the operator's intent, for the outcome detector: the target they centred
            with self.live.lock:
                st.target = nearest_to_centre(st.cell)
        if sub == "P5" and ans == "ok" and st.target is None:
            with self.live.lock:
                c = st.cell
                up = [i for i in range(len(c.scene.objects)) if c.object_position(i)[2] - c.initial_z[i] > judge.LIFT]
                st.target = up[0] if up else None
        return ans
