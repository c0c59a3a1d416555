"""P1-P7 of the disinfection task (section 5.2) as executive modules, autonomous and manual.

:class:`DoorModules` is the disinfection cell's :class:`~vaplan.sim.CellProvider`
(``Executive(task, policy, modules=DoorModules(...))``): every node of the cell's task graph runs
on one simulated :class:`~vaplan.sim.disinfection.door_world.DoorCell` per trial.

**Autonomous modules** (:mod:`~vaplan.sim.disinfection.door_autonomous`) use the robot's perception
of the rendered RGB-D frame and the thesis' sliding-mode controllers (Eq. 4.15-4.25). **Manual
modules** (:mod:`~vaplan.sim.disinfection.door_manual`) are simulated operators who decide only
from the HUD (:mod:`~vaplan.sim.disinfection.door_operators`), or a person in a
:class:`~vaplan.sim.disinfection.door_teleop.TeleopDoor` session (``live=``).

**Outcomes** come from the physics and the judge (:mod:`~vaplan.sim.disinfection.door_judge`, the
only reader of ground truth). A failed module returns :class:`~vaplan.runtime.Fault`; where the
process goes next is the task graph's ``failure_to``. After a fault the executive runs this
provider's **recovery** module: a failure that goes to the start node is a **reset** (the robot
parks the arm and drives back to where the trial started), any other failure transition backs the
nozzle off (:mod:`~vaplan.sim.disinfection.door_motion`); both in simulated time, so the recovery's
cost is measured, not assumed.

Durations are simulated seconds: physics time plus the robot's per-frame processing
(:data:`~vaplan.sim.disinfection.door_autonomous.PROCESS_S`) or the operator's decision and
reaction times. The arm travels folded (:data:`~vaplan.sim.disinfection.door_arm.STOW`): the first
module of a trial, and the first after a reset, begins by unfolding it, a planned motion
(:func:`~vaplan.sim.disinfection.door_arm.move_arm`) whose time is that module's.
"""

from __future__ import annotations

import math

from vaplan.errors import InputError
from vaplan.runtime import Success
from vaplan.sim.disinfection.door_autonomous import AUTONOMOUS, PROCESS_S
from vaplan.sim.disinfection.door_judge import JUDGE
from vaplan.sim.disinfection.door_manual import MANUAL
from vaplan.sim.disinfection.door_motion import back_off, ready_arm, reset
from vaplan.sim.disinfection.door_state import MODULE_TIMEOUT, TrialState
from vaplan.sim.disinfection.door_world import DoorCell, DoorScene, generate_door_scene
from vaplan.sim.operator_model import OperatorModel
from vaplan.sim.provider import CellProvider

__all__ = ["DoorModules", "TrialState", "PROCESS_S", "MODULE_TIMEOUT"]


class DoorModules(CellProvider):
    """Module provider running the disinfection cell (see the module docstring).

    Parameters
    ----------
    seed : int
        Layouts, sensor noise and operator noise derive from ``(seed, trial_id)``.
    glare : float
        Glare on the handle's finish in every frame: that fraction of its pixels return no depth
        and its colour washes out (:meth:`DoorCell._apply_glare`).
    glare_node : str, optional
        A node whose autonomous module sees ``node_glare`` on the handle while it runs (the
        ``--perturb`` condition).
    node_glare : float
        That glare (0: none).
    realistic : bool
        The depth camera's realism (:class:`~vaplan.sim.disinfection.door_world.DoorCell`); False:
        the idealised sensor.
    p1 : {"depth", "haar"}
        The autonomous P1: the depth-region detector, or the thesis' Haar cascade on the colour
        image (:mod:`~vaplan.sim.disinfection.door_haar`, the trained cascade of this package).
    **options
        :class:`~vaplan.sim.CellProvider`'s ``operators``, ``scenes``, ``width``, ``height``,
        ``live``, ``live_timeout``.
    """

    provides_recovery = True
    default_operator = OperatorModel("default", height_noise=0.06, tolerance_height=0.02,
                                     tolerance_angle=math.radians(2.0), think=2.0)

    def __init__(self, *, seed: int = 0, glare: float = 0.0, glare_node: str | None = None, node_glare: float = 0.0,
                 realistic: bool = True, p1: str = "depth", **options) -> None:
        if p1 not in ("depth", "haar"):
            raise InputError(f"unknown P1 detector {p1!r}; expected depth or haar", place="p1")
        super().__init__(seed=seed, **options)
        self.realistic = realistic
        self.p1 = p1
        self.glare = glare
        self.glare_node = glare_node
        self.node_glare = node_glare
        self.coverages: list[float] = []

    def new_trial(self, trial_id: str) -> TrialState:
        seed = self.layout_seed(trial_id)
        sc: DoorScene = self.scenes(trial_id) if self.scenes is not None else generate_door_scene(seed=seed)
        st = TrialState(trial_id, DoorCell(sc, width=self.width, height=self.height, seed=seed, glare=self.glare,
                                           realistic=self.realistic))
        if self.live is None:  # the arm travels stowed; a person's console session starts it ready
            st.cell.stow_arm()
            st.stowed = True
        return st

    def finish(self, st) -> None:
        if st.coverage:
            self.coverages.append(st.coverage[-1])
        super().finish(st)

    def dispatch(self, ctx, mode):
        st = self.trial(ctx)
        st.last = (ctx.node, mode)
        if ctx.task.nodes[ctx.node].kind == "fixed" or mode == "fixed":
            return Success(ctx.successors[0], 0.0)
        succ = ctx.successors
        if ctx.subtask == "P2" and mode == "autonomous" and st.target is None and len(succ) == 1 \
                and ctx.task.nodes[succ[0]].subtask == "P1":
            return Success(succ[0], 0.0)  # autonomous alignment needs the target first (section 5.2)
        return None

    def autonomous_module(self, st, ctx, rng):
        ready_arm(st)
        module = AUTONOMOUS[ctx.subtask]
        if ctx.subtask == "P1" and self.p1 == "haar":
            from vaplan.sim.disinfection.door_autonomous import auto_target_haar as module
        if ctx.node != self.glare_node or self.node_glare <= 0:
            return module(st, rng)
        before = st.cell.glare
        st.cell.glare = max(before, self.node_glare)
        try:
            return module(st, rng)
        finally:
            st.cell.glare = before

    def live_manual(self, st, ctx, rng):
        with self.locked():
            ready_arm(st)  # after a reset the person's arm is unfolded first, as the robot's is
        return super().live_manual(st, ctx, rng)

    def manual_module(self, st, ctx, rng, operator):
        ready_arm(st)
        return MANUAL[ctx.subtask](st, rng, operator)

    def judge(self, st, subtask):
        return JUDGE.after(st, subtask)

    def settle(self, st) -> None:
        st.cell.hold()
        st.cell.advance(2)

    def record(self, ctx, st, t0, extra) -> None:
        if ctx.subtask == "P7":
            st.coverage.append(st.cell.dose.coverage())

    def successor(self, ctx, st) -> str:
        """The outcome this execution reached (several only in a manual P4: to P5 or straight to P6,
        by whether the operator chose a coverage model while bounding)."""
        succ = ctx.successors
        if len(succ) == 1:
            return succ[0]
        want = "P6" if st.model is not None else "P5"
        for s in succ:
            if ctx.task.nodes[s].subtask == want:
                return s
        return succ[0]

    def recovery(self, ctx, st):
        """After a fault: a reset (the failure goes to the start node) parks the arm and drives
        back to where the trial started; any other failure transition stops the spray and backs
        the nozzle off the door."""
        last = st.last
        dest = None
        if last is not None and last[0] == ctx.node:
            groups = ctx.task.nodes[ctx.node].modes[last[1]].groups
            g = groups[min(ctx.group or 0, len(groups) - 1)]
            dest = g.failure_to
        if dest == ctx.task.start:
            return Success(ctx.task.start, reset(st))
        return Success(dest or ctx.node, back_off(st))
