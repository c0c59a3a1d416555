"""Subtasks P1-P5 (thesis section 6.1) as executive modules acting on the MuJoCo cell.

:class:`CellModules` is the picking cell's :class:`~vaplan.sim.CellProvider`: one
:class:`~vaplan.sim.picking.pick_world.Cell` per trial (a new random layout of the condition per
``ctx.trial_id``), and for each node and mode

- **autonomous** modules (:mod:`vaplan.sim.picking.pick_autonomous`) built on the robot's perception
  (:mod:`vaplan.sim.picking.pick_perception`: :func:`vaplan.vision.detect`, the Ch. 2
  :class:`~vaplan.vision.HistogramRecogniser`, :func:`~vaplan.vision.plane_distance`) and the
  sliding-mode controller (:class:`vaplan.control.BinPickingController`, Eq. 4.10-4.14);
- **manual** modules (:mod:`vaplan.sim.picking.pick_manual`) driven by a simulated operator
  (:mod:`vaplan.sim.picking.pick_operators`) who looks at the HUD image and moves the joystick -- the
  same :meth:`Cell.command` interface a live operator uses -- or by a person in a
  :class:`~vaplan.sim.picking.pick_teleop.TeleopCell` session (``live=``);
- the fixed steps (start, the order choice) as zero-time successors, and ``home`` (the skeleton's
  step after a hard fault) as the timed return to the imaging pose, after which the workspace is
  laid out again (a new layout of the condition, as an experimenter resets the items after a hard
  fault), so a restarted pick is an independent attempt with fresh sensor and operator noise.

After each module the outcome detector (:mod:`vaplan.sim.picking.pick_judge`, the only reader of
ground truth) turns what physically happened into the result: hard faults (collision with the
table or a non-target, target lost from view, wrong object, failed grasp, drop) end the module
with :class:`~vaplan.runtime.Fault`; operator re-attempts are :class:`~vaplan.runtime.Retry`.
"""

from __future__ import annotations

from vaplan.runtime.outcomes import Success
from vaplan.sim.picking import pick_judge as judge
from vaplan.sim.picking.pick_autonomous import (
    AUTONOMOUS,
    MODULE_TIMEOUT,
    PERCEPTION_PERIOD,
    PROCESSING_TIME,
    return_to_imaging_pose,
)
from vaplan.sim.picking.pick_manual import MANUAL, nearest_to_centre, select_at
from vaplan.sim.picking.pick_perception import RobotPerception, recogniser
from vaplan.sim.picking.pick_state import Estimate, TrialState
from vaplan.sim.picking.pick_world import (
    REALISM,
    Cell,
    Realism,
    extrinsic_error,
    generate_cell_scene,
)
from vaplan.sim.provider import CellProvider
from vaplan.sim.seeds import seed_of

__all__ = ["CellModules", "TrialState", "Estimate", "PERCEPTION_PERIOD", "PROCESSING_TIME", "MODULE_TIMEOUT",
           "recogniser", "HOME"]

#: The skeleton's node after a hard fault: the timed return to the imaging pose.
HOME = "home"


class CellModules(CellProvider):
    """Module provider running the picking cell (see the module docstring).

    Parameters
    ----------
    condition : {"uncluttered", "cluttered"}
        The layouts' condition.
    seed : int
        Layouts, sensor noise and operator noise derive from ``(seed, trial_id)``, so a trial is
        reproducible whatever else ran before it; the robot's camera-to-gripper error from ``seed``
        alone (one robot per experiment).
    specified : bool, default True (False with ``live=``)
        Each trial asks for one of the four items (drawn from ``(seed, trial_id)``, the same
        after a restart): the robot and the operators look for that item, and picking another one
        is a "wrong object selected" fault. ``False``: any of the four will do.
    realism : Realism
        The world's and the sensors' sources of failure (:data:`~vaplan.sim.picking.pick_world.REALISM`).
    **options
        :class:`~vaplan.sim.CellProvider`'s ``operators``, ``scenes``, ``width``, ``height``,
        ``live``, ``live_timeout``.
    """

    def __init__(self, condition: str = "uncluttered", *, seed: int = 0, specified: bool | None = None,
                 realism: Realism = REALISM, **options) -> None:
        super().__init__(seed=seed, **options)
        self.condition = condition
        self.realism = realism
        self.specified = (self.live is None) if specified is None else bool(specified)
        self.extrinsic = extrinsic_error(seed, realism)
        self.eyes = RobotPerception(self.width, self.height)
        self.homes: dict[str, int] = {}

    def wanted_item(self, trial_id: str, n_targets: int) -> int | None:
        """The item trial ``trial_id`` asks for (``None`` unless :attr:`specified`)."""
        if not self.specified or n_targets < 1:
            return None
        return seed_of(self.seed, trial_id, "item") % n_targets

    def cell(self, scene) -> Cell:
        """A cell of ``scene`` seen through this robot's camera."""
        return Cell(scene, width=self.width, height=self.height, extrinsic=self.extrinsic)

    def new_trial(self, trial_id: str) -> TrialState:
        sc = (self.scenes(trial_id) if self.scenes is not None else
              generate_cell_scene(self.condition, seed=self.layout_seed(trial_id), realism=self.realism))
        return TrialState(trial_id, self.cell(sc), wanted=self.wanted_item(trial_id, sc.n_targets))

    def autonomous_module(self, st, ctx, rng):
        return AUTONOMOUS[ctx.subtask](self, st, ctx, rng)

    def manual_module(self, st, ctx, rng, operator):
        return MANUAL[ctx.subtask](self, st, ctx, rng, operator)

    def judge(self, st, subtask):
        return judge.check(st, subtask)

    def noise_parts(self, ctx, mode):
        # a restarted pick is a new attempt: the context's attempt counts restarts at the start
        # node only, the returns home are counted here
        return (ctx.trial_id, ctx.node, mode, ctx.retry, ctx.attempt + self.homes.get(ctx.trial_id, 0))

    def dispatch(self, ctx, mode):
        node = ctx.task.nodes[ctx.node]
        if ctx.node == HOME:
            return self._home(ctx)
        if node.kind == "fixed" or mode == "fixed":
            if ctx.node == ctx.task.start:
                self.trial(ctx)  # a fresh layout for the trial
            return Success(ctx.successors[0], 0.0)
        st = self.trial(ctx)
        # P1 autonomous needs a selected target: dispatch to P3 first (section 6.1)
        if ctx.subtask == "P1" and mode == "autonomous" and st.estimate is None:
            nxt = [s for s in ctx.successors if ctx.task.nodes[s].subtask == "P3"]
            if nxt:
                return Success(nxt[0], 0.0)
        return None

    def _home(self, ctx):
        """The return to the imaging pose, then a new layout for the restarted pick."""
        st = self.trial(ctx)
        k = self.homes.get(ctx.trial_id, 0) + 1
        self.homes = {ctx.trial_id: k}
        t0 = st.clock0 + st.cell.time
        took = return_to_imaging_pose(st)
        ctx.features.update(clock=[round(t0, 4), round(t0 + took, 4)], processing=0.0)
        self.finish(st)
        scene = generate_cell_scene(self.condition, seed=seed_of(self.seed, ctx.trial_id, "restart", k) % 2**31,
                                    realism=self.realism)
        # the request stands: the restarted pick looks for the same item
        self.state = TrialState(ctx.trial_id, self.cell(scene), wanted=st.wanted, clock0=t0 + took)
        return Success(ctx.successors[0], took)

    def record(self, ctx, st, t0, extra):
        # the trial's simulated clock around the module: trials.db shows that the durations cover it
        ctx.features.update(clock=[round(st.clock0 + t0, 4), round(st.clock0 + st.cell.time, 4)], processing=extra)

    def live_manual(self, st, ctx, rng):
        """A manual subtask done by the person in the teleop session."""
        sub = ctx.subtask
        live = self.live
        if sub == "P3":
            ans, click = live.wait_manual(self.live_timeout)
            if ans != "ok" or click is None:
                return ans if ans != "ok" else "no click"
            with live.lock:
                return select_at(self, st, rng, click)
        ans, _ = live.wait_manual(self.live_timeout)
        if sub == "P1" and st.target is None:
            # the operator's intent, for the outcome detector: the target they centred
            with live.lock:
                st.target = nearest_to_centre(st.cell)
        if sub == "P5" and ans == "ok" and st.target is None:
            with live.lock:
                c = st.cell
                up = [i for i in range(len(c.scene.objects)) if c.object_position(i)[2] - c.initial_z[i] > judge.LIFT]
                st.target = up[0] if up else None
        return ans
