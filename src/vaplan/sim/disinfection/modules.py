"""P1-P7 of the disinfection task (section 5.2) as executive modules, autonomous and manual.

:class:`DoorModules` is a module provider for :class:`vaplan.runtime.Executive`
(``Executive(task, policy, modules=DoorModules(...))``): every node of the cell's task graph runs
on one simulated :class:`~vaplan.sim.disinfection.world.DoorCell` per trial.

**Autonomous modules** use the robot's perception (:mod:`vaplan.sim.disinfection.perception` on the
rendered RGB-D frame) and the thesis' sliding-mode controllers (:mod:`vaplan.control`, Eq.
4.15-4.25). **Manual modules** are simulated operators who decide only from the HUD (the RGB frame,
the left/centre/right distance readouts, the tool's range readout and the system's overlays: the
marker of the coverage start and the tool reticle), through a simple human-like perception: they
find the handle as the patch that differs in colour from the door around it, with their own
noise, latency and decision time (:mod:`vaplan.sim.disinfection.operators`). The HUD picture is
rendered only at a glance that looks at the picture, RGB only: the distance readouts (P2, P3) and
the depth under a click are ray casts of the depth camera at those pixels, P6's overlays need no
picture, and while the robot stands still the last picture is reused. In manual P6/P7 the
kinematic bounds reduce the operator's degrees of freedom (Fig. 4.8): the tool keeps pointing at
the handle and P7's joystick moves the nozzle along the coverage loop.

**Outcomes** come from the physics and the judge (:class:`Judge`, the only reader of ground
truth): a collision of the robot with the door, wall or handle, the handle lost from view, the
base misaligned, bounds or coverage model wrong for the real handle, the nozzle not at the start,
coverage below :data:`~vaplan.sim.disinfection.coverage.COVERAGE_THRESHOLD`. A failed module returns
:class:`~vaplan.runtime.Fault`; where the process goes next is the task graph's ``failure_to``.
After a fault the executive runs this provider's **recovery** module: a failure that goes to
the start node is a **reset** (the robot parks the arm and drives back to where the trial started),
any other failure transition backs the nozzle off; both in simulated time, so the recovery's cost
is measured, not assumed.

Durations are simulated seconds: physics time plus the robot's per-frame processing
(:data:`PROCESS_S`) or the operator's decision and reaction times.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from vaplan.control import V_LIM
from vaplan.runtime import Fault, Retry, Success
from vaplan.sim.cell.operators import PERSISTENCE
from vaplan.sim.disinfection import perception as vis
from vaplan.sim.disinfection.coverage import COVERAGE_THRESHOLD, coverage_path
from vaplan.sim.disinfection.operators import OperatorModel
from vaplan.sim.disinfection.world import (
    CAMERA_HEIGHT,
    DOOR_X,
    STANDOFF,
    DoorCell,
    DoorFrame,
    DoorScene,
    generate_door_scene,
)

__all__ = ["DoorModules", "TrialState", "Judge", "PROCESS_S", "MODULE_TIMEOUT"]

#: Robot processing time per analysed frame, seconds.
PROCESS_S = 0.15
#: A module that has not finished after this many simulated seconds has failed.
MODULE_TIMEOUT = 40.0
#: The camera's distance to the door once aligned (base stand-off minus the camera's offset).
CAMERA_STANDOFF = STANDOFF - 0.09
#: Nozzle stand-off in front of the grip during coverage, metres.
SPRAY_STANDOFF = 0.10
#: Base joystick at full deflection: m/s and rad/s.
JOY_BASE, JOY_YAW, JOY_ARM = 0.25, math.radians(20.0), 0.08


def _seed_of(*parts) -> int:
    return int.from_bytes(hashlib.sha256("/".join(map(str, parts)).encode()).digest()[:8], "little")


@dataclass
class TrialState:
    """What persists between the modules of one trial (the robot's beliefs and the judge's facts)."""

    trial_id: str
    cell: DoorCell
    target: np.ndarray | None = None  # the robot's estimate of the handle (world)
    centre: np.ndarray | None = None  # P4: grip centre (world)
    half: np.ndarray | None = None  # P4: half extents along world x, y, z
    model: str | None = None  # P5: the coverage model
    last: tuple[str, str] | None = None  # the (node, mode) executed last
    coverage: list[float] = field(default_factory=list)  # after each P7 execution
    hud: DoorFrame | None = None  # the HUD image the operator looked at last
    hud_pose: np.ndarray | None = None  # the robot's joint positions when it was rendered
    tracks: int = 0  # manual P3 attempts so far in this trial (the operator remembers a failure)


class Judge:
    """Outcome detection from the simulator's ground truth (never used to act)."""

    MAX_YAW = math.radians(3.5)
    MAX_DISTANCE = 0.06
    MAX_LATERAL = 0.05
    MAX_CENTRE = 0.03
    MAX_START = 0.035

    @staticmethod
    def collision(st: TrialState) -> str | None:
        return f"collision with the {st.cell.collisions[0].replace('handle_', 'handle ')}" if st.cell.collisions else None

    @staticmethod
    def in_view(st: TrialState) -> bool:
        c = st.cell
        col, row, z = c.project(c.handle_center())
        return z > 0 and 4 <= col <= c.width - 5 and 4 <= row <= c.height - 5

    def after(self, st: TrialState, sub: str) -> str | None:
        """The fault of subtask ``sub`` just run, or None (success)."""
        c = st.cell
        hit = self.collision(st)
        if hit:
            return hit
        truth = c.handle_center()
        if sub in ("P1", "P2", "P3") and not self.in_view(st):
            return "tracking lost: handle out of view"
        if sub == "P1":
            if st.target is None or np.linalg.norm(st.target - truth) > 0.08:
                return "wrong target"
        elif sub == "P2":
            x, y, yaw = c.base_pose
            if abs(yaw) > self.MAX_YAW:
                return f"misaligned: base {math.degrees(yaw):+.1f} deg to the door"
            if abs((DOOR_X - x) - STANDOFF) > 0.10:
                return "misaligned: not at the stand-off"
        elif sub == "P3":
            b = c.to_base(truth)
            if abs(b[1]) > self.MAX_LATERAL:
                return f"tracking: handle {100 * b[1]:+.0f} cm off the arm's line"
            if abs((DOOR_X - c.base_pose[0]) - STANDOFF) > self.MAX_DISTANCE:
                return "tracking: not at the working distance"
        elif sub == "P4":
            if st.centre is None or np.linalg.norm(st.centre[1:] - truth[1:]) > self.MAX_CENTRE:
                return "kinematic bounds off the handle"
        elif sub == "P5":
            if st.model != c.scene.handle:
                return f"coverage model {st.model} for a {c.scene.handle}"
        elif sub == "P6":
            start = self.start_point(st)
            if start is None or np.linalg.norm(c.nozzle - start) > self.MAX_START:
                return "nozzle not at the coverage start"
        elif sub == "P7":
            cov = st.cell.dose.coverage()
            if cov < COVERAGE_THRESHOLD:
                return f"coverage {100 * cov:.1f}% below {100 * COVERAGE_THRESHOLD:.0f}%"
        return None

    @staticmethod
    def start_point(st: TrialState) -> np.ndarray | None:
        if st.centre is None or st.half is None:
            return None
        pos, _ = coverage_path(st.centre, st.half, st.model or "knob", standoff=SPRAY_STANDOFF)
        return pos[0]


JUDGE = Judge()


class DoorModules:
    """Module provider running the disinfection cell (see the module docstring).

    Parameters
    ----------
    seed : int
        Layouts, sensor noise and operator noise derive from ``(seed, trial_id)``.
    operators : mapping name -> OperatorModel
        Looked up by ``ctx.operator_id`` (a default operator otherwise).
    scenes : callable, optional
        ``scenes(trial_id) -> DoorScene`` overriding the random layouts (tests, ``--perturb``).
    glare : float
        Glare on the handle's finish: that fraction of its pixels return no depth and its colour
        washes out (the ``--perturb`` condition; :meth:`DoorCell._apply_glare`).
    """

    def __init__(self, *, seed: int = 0, operators: dict[str, OperatorModel] | None = None,
                 scenes=None, width: int = 320, height: int = 240, glare: float = 0.0) -> None:
        self.seed = seed
        self.operators = dict(operators or {})
        self.default_operator = OperatorModel("default", height_noise=0.06, tolerance_height=0.02,
                                              tolerance_angle=math.radians(2.0), think=2.0)
        self.scenes = scenes
        self.width, self.height = width, height
        self.glare = glare
        self.state: TrialState | None = None
        self.frames = 0
        self.sim_seconds = 0.0
        self.coverages: list[float] = []

    #: The executive asks this provider for recovery modules (run after a fault the task graph
    #: sends somewhere): their simulated time is the measured recovery cost.
    provides_recovery = True

    # -- provider ---------------------------------------------------------------------------
    def module_for(self, node: str, mode: str):
        if mode == "recovery":
            return self.recover

        def run(ctx, _mode=mode):
            return self.execute(ctx, _mode)

        return run

    def recover(self, ctx):
        """After a fault: a reset (the failure goes to the start node) parks the arm and drives
        back to where the trial started; any other failure transition stops the spray and backs
        the nozzle off the door."""
        st = self._state(ctx)
        last = st.last
        dest = None
        if last is not None and last[0] == ctx.node:
            groups = ctx.task.nodes[ctx.node].modes[last[1]].groups
            g = groups[min(ctx.group or 0, len(groups) - 1)]
            dest = g.failure_to
        if dest == ctx.task.start:
            return Success(ctx.task.start, _reset(st))
        return Success(dest or ctx.node, _back_off(st))

    def layout_seed(self, key: str) -> int:
        """The seed of trial ``key``'s random layout and sensor noise (``generate_door_scene(seed=)``)."""
        return _seed_of(self.seed, key) % 2**31

    def cell(self, ctx) -> DoorCell:
        """The cell of ``ctx``'s trial, built at the trial's first module (a new trial closes the
        previous trial's cell)."""
        return self._state(ctx).cell

    def _state(self, ctx) -> TrialState:
        st = self.state
        if st is None or st.trial_id != ctx.trial_id:
            if st is not None:
                self._finish(st)
            seed = self.layout_seed(ctx.trial_id)
            sc: DoorScene = self.scenes(ctx.trial_id) if self.scenes is not None else generate_door_scene(seed=seed)
            st = self.state = TrialState(ctx.trial_id, DoorCell(sc, width=self.width, height=self.height, seed=seed,
                                                                glare=self.glare))
        return st

    def _finish(self, st: TrialState) -> None:
        self.frames += st.cell.frames_rendered
        self.sim_seconds += st.cell.time
        if st.coverage:
            self.coverages.append(st.coverage[-1])
        st.cell.close()

    def close(self) -> None:
        if self.state is not None:
            self._finish(self.state)
            self.state = None

    def manual_module(self, sub: str):
        """The manual module of subtask ``sub``, ``(state, rng, operator) -> (verdict, extra seconds)``:
        the simulated operator's (a live provider answers with a person instead)."""
        return _MANUAL[sub]

    def execute(self, ctx, mode: str):
        """Run the module of ``ctx.node`` in ``mode`` on this trial's cell."""
        node = ctx.task.nodes[ctx.node]
        st = self._state(ctx)
        st.last = (ctx.node, mode)
        if node.kind == "fixed" or mode == "fixed":
            return Success(ctx.successors[0], 0.0)
        sub = ctx.subtask
        rng = np.random.default_rng(_seed_of(self.seed, ctx.trial_id, ctx.node, mode, ctx.retry, ctx.attempt,
                                             getattr(ctx, "visit", 0)))
        succ = list(ctx.successors)
        if sub == "P2" and mode == "autonomous" and st.target is None and len(succ) == 1 \
                and ctx.task.nodes[succ[0]].subtask == "P1":
            return Success(succ[0], 0.0)  # autonomous alignment needs the target first (section 5.2)
        c = st.cell
        t0 = c.time
        c.collisions.clear()
        if mode == "autonomous":
            verdict, extra = _AUTO[sub](st, rng)
        else:
            op = self.operators.get(ctx.operator_id, self.default_operator).at_trial(ctx.trial_index)
            verdict, extra = self.manual_module(sub)(st, rng, op)
        c.hold()
        c.advance(2)
        dur = c.time - t0 + extra
        if sub == "P7":
            st.coverage.append(c.dose.coverage())
        if verdict not in ("ok", "retry"):
            return Fault(verdict, dur)
        hard = JUDGE.after(st, sub)
        if hard is not None:
            return Fault(hard, dur)
        if verdict == "retry":
            return Retry("operator re-attempt", dur)
        return Success(_successor(ctx, st, succ), dur)


def _successor(ctx, st: TrialState, succ: list[str]) -> str:
    """The outcome this execution reached (several only in a manual P4: to P5 or straight to P6,
    by whether the operator chose a coverage model while bounding)."""
    if len(succ) == 1:
        return succ[0]
    want = "P6" if st.model is not None else "P5"
    for s in succ:
        if ctx.task.nodes[s].subtask == want:
            return s
    return succ[0]


# ---------------------------------------------------------------------------------------------
# shared pieces
# ---------------------------------------------------------------------------------------------


def _reset(st: TrialState) -> float:
    """Park the arm and drive back to the trial's start pose (simulated); return the seconds."""
    c = st.cell
    t0 = c.time
    c.hold()
    c.advance(10)  # 0.5 s: stop, spray off
    c.home_arm()
    extra = 2.0  # the arm's parking motion
    sx, sy, syaw = c.scene.start
    for _ in range(int(MODULE_TIMEOUT / 0.05)):
        x, y, yaw = c.base_pose
        b = c.to_base([sx, sy, 0.0])
        if abs(b[0]) < 0.02 and abs(b[1]) < 0.02 and abs(yaw - syaw) < 0.02:
            break
        c.drive(float(np.clip(1.5 * b[0], -0.3, 0.3)), float(np.clip(1.5 * b[1], -0.3, 0.3)),
                float(np.clip(2.0 * (syaw - yaw), -0.5, 0.5)))
        c.advance(1)
    c.hold()
    c.collisions.clear()
    st.target = st.centre = st.half = None
    st.model = None
    return c.time - t0 + extra


def _back_off(st: TrialState) -> float:
    """Stop the spray and pull the nozzle 8 cm back from the door (the recovery of a failure that
    continues at an earlier node), then let go of the aim point: kept, the arm would go on turning
    the tool towards that world point while the base drives, winding the wrist onto its limits;
    return the seconds."""
    c = st.cell
    t0 = c.time
    c.hold()
    goal = c.nozzle - np.array([0.08 * math.cos(c.base_pose[2]), 0.08 * math.sin(c.base_pose[2]), 0.0])
    _servo_nozzle(st, goal, c.nozzle + 0.3 * c.nozzle_axis, tol=0.01, timeout=3.0)
    c.hold()
    c.aim = None  # the arm holds its joints: the next node may drive the base (P1, P2 -> P3; P4 -> P2)
    c.collisions.clear()
    return c.time - t0 + 0.5


def _look(st: TrialState):
    """The robot's analysis of a fresh frame: (frame, plane, handle detection)."""
    c = st.cell
    f = c.frame()
    plane = vis.door_plane(f.depth, f.focal)
    det = vis.find_handle(f.depth, f.focal, plane) if plane is not None else None
    return f, plane, det


def _cam_to_world(cell: DoorCell, p_cam) -> np.ndarray:
    x, y, z = (float(v) for v in p_cam)
    return cell.to_world([0.09 + z, -x, CAMERA_HEIGHT + y])


def _run_for(st: TrialState, seconds: float) -> None:
    st.cell.advance(max(1, int(round(seconds / 0.05))))


def _base_errors(st: TrialState, f, plane):
    """Thesis base-controller errors (m): lateral offset of the target (right positive), the
    distance still to go, and the left/right edge distances minus the stand-off (the δH proxy)."""
    left, _centre, right = vis.hud_distances(f.depth)
    ex = 0.0
    if st.target is not None:
        ex = -float(st.cell.to_base(st.target)[1])
    ey = plane.distance - CAMERA_STANDOFF
    ey1 = (left if math.isfinite(left) else plane.distance) - CAMERA_STANDOFF
    ey2 = (right if math.isfinite(right) else plane.distance) - CAMERA_STANDOFF
    return ex, ey, ey1, ey2


def _servo_nozzle(st: TrialState, goal: np.ndarray, aim: np.ndarray, *, tol: float = 0.008,
                  timeout: float = 15.0, spray: bool = False, speed: float = 0.15) -> bool:
    """Drive the nozzle to ``goal`` (world), aiming at ``aim``; True when within ``tol``.

    The arm law is Eq. 4.25 in its near region on every axis: ``v = V_LIM * 0.05/cm * e`` (a 2/s
    proportional gain), its norm saturated at ``speed`` (below V_LIM: the tool is near a door)."""
    c = st.cell
    c.spraying = spray
    gain = V_LIM * 0.05 * 100.0
    for _ in range(int(timeout / 0.05)):
        e = c.to_base(goal) - c.to_base(c.nozzle)
        n = float(np.linalg.norm(e))
        if n < tol:
            return True
        v = gain * e
        vn = float(np.linalg.norm(v))
        if vn > speed:
            v *= speed / vn
        c.reach(v, aim)
        c.advance(1)
        if c.collisions:
            return False
    return False


def _follow(st: TrialState, pos: np.ndarray, aims: np.ndarray, *, speed: float = 0.05,
            progress=None, spray: bool = True) -> bool:
    """Move the nozzle along the polyline ``pos`` (aiming along ``aims``) at ``speed``: a set point
    advancing along the path, tracked with feed-forward plus the Eq. 4.25 near-region gain.
    ``progress(dt)`` (optional) returns the path length to advance in one period (an operator's
    joystick); False on a collision."""
    c = st.cell
    c.spraying = spray
    seg = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(cum[-1])
    s = 0.0
    gain = V_LIM * 0.05 * 100.0

    def at(sv):
        i = int(np.clip(np.searchsorted(cum, sv, side="right") - 1, 0, len(seg) - 1))
        f = 0.0 if seg[i] == 0 else (sv - cum[i]) / seg[i]
        return pos[i] + f * (pos[i + 1] - pos[i]), aims[i] + f * (aims[i + 1] - aims[i]), pos[i + 1] - pos[i]

    while s < total:
        ds = speed * 0.05 if progress is None else max(0.0, progress(0.05))
        if ds <= 0:
            break
        s = min(total, s + ds)
        goal, aim, d = at(s)
        ff = d / max(float(np.linalg.norm(d)), 1e-9) * ds / 0.05
        e = c.to_base(goal) - c.to_base(c.nozzle)
        yaw = c.base_pose[2]
        cz, sz = math.cos(yaw), math.sin(yaw)
        ff_b = np.array([cz * ff[0] + sz * ff[1], -sz * ff[0] + cz * ff[1], ff[2]])
        c.reach(ff_b + gain * e, aim)
        c.advance(1)
        if c.collisions:
            c.spraying = False
            return False
    c.spraying = False
    return True


# ---------------------------------------------------------------------------------------------
# autonomous modules
# ---------------------------------------------------------------------------------------------


def auto_target(st: TrialState, rng):
    """P1: find the handle in up to three frames."""
    extra = 0.0
    for _ in range(3):
        f, plane, det = _look(st)
        extra += PROCESS_S
        if det is not None:
            cen, _ = vis.handle_bounds(det)
            st.target = _cam_to_world(st.cell, cen)
            return "ok", extra
        _run_for(st, 0.3)
    return "target not found", extra


def auto_align(st: TrialState, rng):
    """P2: align the base parallel to the door at the stand-off (Eq. 4.15-4.19, 4.24)."""
    from vaplan.control import DisinfectionBaseController

    ctl = DisinfectionBaseController(moving_mass=3.0)
    c = st.cell
    extra = 0.0
    for _ in range(int(MODULE_TIMEOUT / 0.2)):
        f, plane, det = _look(st)
        extra += PROCESS_S * 0.3
        if plane is None:
            return "door plane lost", extra
        if det is not None:
            cen, _ = vis.handle_bounds(det)
            st.target = _cam_to_world(c, cen)
        ex, ey, ey1, ey2 = _base_errors(st, f, plane)
        if abs(ey) < 0.02 and abs(plane.yaw) < math.radians(1.0):
            return "ok", extra
        cmd = ctl.command(ex, ey, ey1, ey2)
        fwd = cmd.vy if abs(ey) > 0.05 else float(np.clip(1.0 * ey, -0.05, 0.05))
        yaw_rate = -cmd.wz if abs(ey) < 0.25 else 0.0
        if abs(ey) < 0.25 and abs(plane.yaw) > math.radians(1.0) and abs(yaw_rate) < 0.02:
            yaw_rate = 0.02 * math.copysign(1.0, plane.yaw)
        c.drive(fwd, -cmd.vx, yaw_rate)
        c.advance(4)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "alignment timeout", extra


def auto_track(st: TrialState, rng):
    """P3: centre the handle on the arm's line at the working distance."""
    c = st.cell
    extra = 0.0
    lost = 0
    for _ in range(int(MODULE_TIMEOUT / 0.2)):
        f, plane, det = _look(st)
        extra += PROCESS_S * 0.3
        if det is None:
            lost += 1
            if lost >= 5:
                return "tracking lost", extra
            c.hold()
            c.advance(4)
            continue
        lost = 0
        cen, _ = vis.handle_bounds(det)
        st.target = _cam_to_world(c, cen)
        b = c.to_base(st.target)
        e_lat = float(b[1])
        e_fwd = float(plane.distance - CAMERA_STANDOFF) if plane is not None else 0.0
        yaw = plane.yaw if plane is not None else 0.0
        if abs(e_lat) < 0.015 and abs(e_fwd) < 0.02:
            return "ok", extra
        c.drive(float(np.clip(1.2 * e_fwd, -0.15, 0.15)), float(np.clip(1.2 * e_lat, -0.15, 0.15)),
                float(np.clip(0.8 * yaw, -0.1, 0.1)))
        c.advance(4)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "tracking timeout", extra


def auto_bounds(st: TrialState, rng):
    """P4: the handle's extent and pose from the depth region (two frames, pooled)."""
    pts = []
    for _ in range(2):
        f, plane, det = _look(st)
        if det is not None:
            pts.append(det.points)
        _run_for(st, 0.1)
    if not pts:
        return "handle not found for bounds", 2 * PROCESS_S
    det = vis.HandleDetection((0.0, 0.0), (0, 0, 0, 0), 0, np.concatenate(pts))
    cen, half = vis.handle_bounds(det)
    st.centre = _cam_to_world(st.cell, cen)
    st.half = np.array([half[2], half[0], half[1]])  # world x (depth), y (width), z (height)
    return "ok", 2 * PROCESS_S


def auto_mode(st: TrialState, rng):
    """P5: the coverage model by the bounds' aspect ratio."""
    if st.half is None:
        return "no kinematic bounds", PROCESS_S
    st.model = vis.classify_handle(st.half[1], st.half[2])
    return "ok", PROCESS_S


def auto_place(st: TrialState, rng):
    """P6: the nozzle to the coverage start, aimed at the handle."""
    start = Judge.start_point(st)
    if start is None:
        return "no coverage plan", 0.0
    aim = st.centre
    ok = _servo_nozzle(st, start, aim, timeout=20.0)
    if st.cell.collisions:
        return JUDGE.collision(st), PROCESS_S
    return ("ok" if ok else "placement timeout"), PROCESS_S


def auto_cover(st: TrialState, rng):
    """P7: the conic-prism loop with the spray on."""
    if st.centre is None or st.half is None:
        return "no coverage plan", 0.0
    pos, aims = coverage_path(st.centre, st.half, st.model or "knob", standoff=SPRAY_STANDOFF)
    if not _follow(st, pos, aims, speed=0.06):
        return JUDGE.collision(st), 0.0
    return "ok", 0.0


_AUTO = {"P1": auto_target, "P2": auto_align, "P3": auto_track, "P4": auto_bounds, "P5": auto_mode,
         "P6": auto_place, "P7": auto_cover}


# ---------------------------------------------------------------------------------------------
# simulated operators (HUD only)
# ---------------------------------------------------------------------------------------------


def _think(st: TrialState, op: OperatorModel, rng) -> float:
    """Decision time before acting (lognormal with mean ``op.think``), spent with the robot held."""
    return float(op.think * rng.lognormal(-0.125, 0.5))


def _patches(rgb: np.ndarray, near=None):
    """What a person sees: the handle is a compact patch that stands out from what surrounds it
    (local contrast, not a colour they were told), away from the picture's border; the nozzle is
    the blue patch. The handle is the largest such patch, or with ``near`` (an image point: where
    they saw it last) the one nearest that point. Returns (handle region mask, nozzle mask)."""
    from scipy import ndimage

    img = rgb.astype(np.float32)
    h, w, _ = img.shape
    local = ndimage.uniform_filter(img, size=(31, 31, 1), mode="nearest")
    d = img - local
    diff2 = np.einsum("ijk,ijk->ij", d, d)
    blue = (img[..., 2] > img[..., 0] + 40) & (img[..., 2] > img[..., 1] + 10)
    cand = diff2 > 28.0 * 28.0
    rr, cc = np.nonzero(blue)
    if len(rr):  # the nozzle and 3 px around it are not a handle (dilated within its box)
        r0, r1, c0, c1 = max(0, rr.min() - 3), min(h, rr.max() + 4), max(0, cc.min() - 3), min(w, cc.max() + 4)
        cand[r0:r1, c0:c1] &= ~ndimage.binary_dilation(blue[r0:r1, c0:c1], iterations=3)
    cand[int(h * 0.85):, :] = False
    lab, n = ndimage.label(cand)
    handle = None
    best = 0.0
    for k, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        r0, r1, c0, c1 = sl[0].start, sl[0].stop, sl[1].start, sl[1].stop
        bh, bw = r1 - r0, c1 - c0
        if r0 <= 1 or c0 <= 1 or r1 >= h - 1 or c1 >= w - 1 or bh > 0.6 * h or bw > 0.6 * w:
            continue  # door edges, the floor line, the frame's border: not a handle
        mask = lab[sl] == k
        area = float(mask.sum())
        if area < 6 or max(bh, bw) > 20 * max(1, min(bh, bw)):  # a pull bar near is 13:1
            continue
        score = area
        if near is not None:
            pr, pc = np.nonzero(mask)
            score = -math.hypot(pc.mean() + c0 - near[0], pr.mean() + r0 - near[1])
        if handle is None or score > best:
            best, handle = score, lab == k
    return (np.zeros(cand.shape, bool) if handle is None else handle), blue


#: Joint motion (m, rad) below which the HUD picture is the one the operator saw last.
STILL = 1e-4


def _glance(st: TrialState, *, rgb: bool = True, depth: bool = True) -> DoorFrame:
    """The HUD picture at the operator's glance: a new render only if the robot moved since the
    last one (its own joint readings; a still robot in a still room shows the same picture) or
    the last one lacks an image this glance needs. What the operator then judges is theirs."""
    c = st.cell
    q = np.array(c.data.qpos)
    f = st.hud
    if (f is not None and st.hud_pose is not None and (f.rgb is not None or not rgb)
            and (f.depth is not None or not depth) and float(np.max(np.abs(q - st.hud_pose))) < STILL):
        return f
    f = c.frame(rgb=rgb, depth=depth)
    st.hud, st.hud_pose = f, q
    return f


def _seen_handle(st: TrialState, op: OperatorModel, rng, bias: np.ndarray | None = None, near=None):
    """The operator's glance: the handle's image centre and box as they judge them, or None.
    ``bias`` (4 pixels: the box's corners) is a misjudgement they keep from look to look; the rest
    of their error is fresh at each look (together ``px_noise``); ``near`` (an image point) is
    where they look for it (:func:`_patches`)."""
    f = _glance(st, depth=False)
    handle, _ = _patches(f.rgb, near)
    if not handle.any():
        return f, None, None
    rr, cc = np.nonzero(handle)
    fresh = op.px_noise if bias is None else op.px_noise * math.sqrt(1 - PERSISTENCE**2)
    centre = np.array([cc.mean(), rr.mean()]) + rng.normal(0, fresh, 2)
    box = np.array([cc.min(), rr.min(), cc.max(), rr.max()], float) + rng.normal(0, fresh, 4)
    if bias is not None:
        centre, box = centre + (bias[:2] + bias[2:]) / 2, box + bias
    return f, centre, box


def _readouts(st: TrialState) -> tuple[float, float, float]:
    """The HUD's left, centre and right distance readouts (:func:`perception.hud_distances`'s
    windows), sampled from the depth camera every 4th pixel without rendering a frame."""
    c = st.cell
    wins = vis.hud_window_pixels(c.height, c.width, stride=4)
    z = c.depth_at(np.concatenate([w[0] for w in wins]), np.concatenate([w[1] for w in wins]))
    out = []
    for part in np.split(z, np.cumsum([len(w[0]) for w in wins])[:-1]):
        ok = part > 0.05
        out.append(float(np.median(part[ok])) if ok.any() else math.nan)
    return out[0], out[1], out[2]


def _hud_readouts(st: TrialState, op: OperatorModel, rng):
    left, centre, right = _readouts(st)
    noisy = [v * (1 + rng.normal(0, op.height_noise * 0.3)) if math.isfinite(v) else math.nan
             for v in (left, centre, right)]
    return noisy


def _click_to_world(st: TrialState, col: float, row: float) -> np.ndarray | None:
    """The system turns the operator's click into a point: the nearest valid depth in the 7 x 7
    pixels around it (the handle, not the door behind it)."""
    c = st.cell
    c0, r0 = int(round(col)), int(round(row))
    if not (0 <= c0 < c.width and 0 <= r0 < c.height):
        return None
    rr, cc = np.mgrid[max(0, r0 - 3):min(c.height, r0 + 4), max(0, c0 - 3):min(c.width, c0 + 4)]
    win = c.depth_at(cc.ravel(), rr.ravel())
    ok = np.isfinite(win) & (win > 0.05)
    if not ok.any():
        return None
    z = float(np.min(win[ok]))
    cx, cy = (c.width - 1) / 2, (c.height - 1) / 2
    return _cam_to_world(c, [(col - cx) / c.focal * z, (cy - row) / c.focal * z, z])


#: P1's search when the operator sees no handle: turn (rad) and step forward (m) before the next look.
SEARCH = ((-0.17, 0.0), (0.34, 0.0), (-0.17, 0.2))


def manual_target(st: TrialState, rng, op: OperatorModel):
    """P1: the operator finds the handle on the HUD and clicks it; the system marks the click, and
    while the mark looks off the handle by more than their tolerance they click again (at most
    twice more; their misjudgement of the picture partly persists). Seeing no handle, they search:
    turn the robot right, then left, then step closer (:data:`SEARCH`) and look again."""
    c = st.cell
    extra = _think(st, op, rng)
    for turn, step in (*SEARCH, (None, 0.0)):
        bias = rng.normal(0, op.px_noise * PERSISTENCE, 4)
        f, centre, _box = _seen_handle(st, op, rng, bias)
        extra += op.latency + 1.0  # searching the picture
        if centre is not None:
            clicks = [centre]
            for _ in range(2):
                _f, now, _b = _seen_handle(st, op, rng, bias)
                if now is None or np.hypot(*(np.mean(clicks, axis=0) - now)) <= op.tolerance_px:
                    break
                clicks.append(now)
                extra += op.latency + 1.0
            p = _click_to_world(st, *np.mean(clicks, axis=0))
            if p is not None:
                st.target = p
                return "ok", extra
        if turn is None:
            break
        for _ in range(int(round(abs(turn) / JOY_YAW / 0.05))):  # the turn at full joystick
            c.drive(0.0, 0.0, math.copysign(JOY_YAW, turn))
            c.advance(1)
        for _ in range(int(round(step / JOY_BASE / 0.05))):
            c.drive(JOY_BASE, 0.0, 0.0)
            c.advance(1)
        c.hold()
        c.advance(4)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator found no handle", extra


def manual_align(st: TrialState, rng, op: OperatorModel):
    """P2: the operator drives the base with the joystick until the HUD's left and right readouts
    agree and the centre readout shows the stand-off."""
    c = st.cell
    extra = _think(st, op, rng)
    steps = max(1, int(round(op.glance / 0.05)))
    pending = []
    for _ in range(int(MODULE_TIMEOUT / (0.05 * steps))):
        left, centre, right = _hud_readouts(st, op, rng)  # P2 is done on the readouts: no picture
        pending.append((left, centre, right))
        lag = int(round(op.latency / (0.05 * steps)))
        if len(pending) <= lag:
            c.advance(steps)
            continue
        left, centre, right = pending[-1 - lag]
        if not all(math.isfinite(v) for v in (left, centre, right)):
            c.advance(steps)
            continue
        e_d = centre - CAMERA_STANDOFF
        e_y = left - right
        if abs(e_d) < op.tolerance_height and abs(e_y) < op.tolerance_height:
            c.hold()
            # one more look: a re-attempt if it looks off after stopping
            l2, c2, r2 = _hud_readouts(st, op, rng)
            if all(math.isfinite(v) for v in (l2, c2, r2)) and abs(c2 - CAMERA_STANDOFF) > op.recheck * op.tolerance_height * 2:
                return "retry", extra
            return "ok", extra
        a = op.aggressiveness
        fwd = JOY_BASE * float(np.clip(a * e_d / 0.4 + rng.normal(0, op.hand_noise), -1, 1))
        yaw = -JOY_YAW * float(np.clip(a * e_y / 0.15 + rng.normal(0, op.hand_noise), -1, 1)) if abs(e_d) < 0.3 else 0.0
        c.drive(fwd, 0.0, yaw)
        c.advance(steps)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator ran out of time", extra


def _turn(st: TrialState, angle: float) -> None:
    """Turn the base on the spot by ``angle`` (rad) at full joystick, then hold."""
    c = st.cell
    for _ in range(int(round(abs(angle) / JOY_YAW / 0.05))):
        c.drive(0.0, 0.0, math.copysign(JOY_YAW, angle))
        c.advance(1)
    c.hold()
    c.advance(4)


#: Manual P3: a patch further than this from where the operator saw the handle last is something
#: else (pixels; the handle moves a few pixels between glances).
TRACK_GATE = 40.0


def manual_track(st: TrialState, rng, op: OperatorModel):
    """P3: the operator slides the base sideways until the handle sits on the HUD's centre line
    (where the arm works), judging from their last few glances; a handle out of the picture is
    looked for on the side they last saw it. They keep their eyes on the handle: each glance looks
    for it near where they saw it last (the P1 mark at first), a patch further than
    :data:`TRACK_GATE` is something else (the robot's own arm), and after three such glances they
    look at the whole picture again. Seeing no handle and knowing no side, they turn the robot
    right, then left (:data:`SEARCH`'s turns); seen while turned, they turn back and slide that
    way, else they sweep sideways (right 2 s, left 4 s, ...). A repeated attempt in the trial (the last one failed) starts
    with another correction: one slide by the P1 mark's offset from the arm's line (the system's
    readout of the clicked point), then the fine tracking."""
    c = st.cell
    extra = _think(st, op, rng)
    st.tracks += 1
    steps = max(1, int(round(op.glance / 0.05)))
    want_col = (c.width - 1) / 2
    seen: list[float] = []
    last_side = 0.0
    anchor = None
    if st.target is not None:
        last_side = float(np.sign(-c.to_base(st.target)[1]))
        if st.tracks > 1:  # the slide they judge from the mark's offset, at half joystick
            offset = float(c.to_base(st.target)[1]) * (1 + rng.normal(0, op.height_noise))
            for _ in range(int(round(abs(offset) / (JOY_BASE * 0.5) / 0.05))):
                c.drive(0.0, math.copysign(JOY_BASE * 0.5, offset), 0.0)
                c.advance(1)
            c.hold()
            c.advance(4)
            extra += op.latency
            if c.collisions:
                return JUDGE.collision(st), extra
        col, row, z = c.project(st.target)
        anchor = np.array([col, row]) if z > 0 else None
    missed = 0
    search = [turn for turn, _step in SEARCH if turn]
    turned = 0.0
    sweep = left_in = 0
    for _ in range(int(MODULE_TIMEOUT / (0.05 * steps))):
        f, centre, _ = _seen_handle(st, op, rng, near=anchor)
        a = op.aggressiveness
        if centre is not None and anchor is not None and np.hypot(*(centre - anchor)) > TRACK_GATE:
            centre = None  # not the handle they were following
            missed += 1
            if missed >= 3:
                anchor, missed = None, 0
        if turned and (centre is not None or not search):
            # seen while turned (or not at all): turn back, then slide the way it was
            last_side = -math.copysign(1.0, turned) if centre is not None else 1.0
            sweep = left_in = 0 if centre is not None else int(2.0 / (0.05 * steps))
            _turn(st, -turned)
            turned, centre, anchor = 0.0, None, None
            extra += op.latency
        if centre is None and last_side == 0.0 and search:
            turn = search.pop(0)  # nowhere in the picture and no side known: look around
            _turn(st, turn)
            turned += turn
            if c.collisions:
                return JUDGE.collision(st), extra
            continue
        if centre is None:
            seen.clear()
            if sweep:  # not found by looking around: sweep sideways, each leg twice as long
                left_in -= 1
                if left_in <= 0:
                    last_side, sweep = -last_side, 2 * sweep
                    left_in = sweep
            c.drive(0.0, -JOY_BASE * 0.3 * last_side, 0.0)  # towards where it was
            c.advance(steps)
            if c.collisions:
                return JUDGE.collision(st), extra
            continue
        anchor, missed, sweep = centre, 0, 0
        seen = (seen + [centre[0] - want_col])[-3:]
        e_px = float(np.mean(seen))
        last_side = float(np.sign(e_px))
        _l, dist, _r = _hud_readouts(st, op, rng)
        e_d = (dist - CAMERA_STANDOFF) if math.isfinite(dist) else 0.0
        if abs(e_d) < 2 * op.tolerance_height:
            e_d = 0.0  # P2 set the distance; only a clear error is corrected here
        if len(seen) == 3 and abs(e_px) < op.tolerance_px and e_d == 0.0:
            c.hold()
            p = _click_to_world(st, *centre)
            st.target = p if p is not None else st.target
            return "ok", extra + op.latency
        left = -JOY_BASE * 0.5 * float(np.clip(a * e_px / 60 + rng.normal(0, op.hand_noise), -1, 1))
        fwd = JOY_BASE * 0.5 * float(np.clip(a * e_d / 0.3 + rng.normal(0, op.hand_noise), -1, 1))
        c.drive(fwd, left, 0.0)
        c.advance(steps)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator ran out of time", extra


def manual_bounds(st: TrialState, rng, op: OperatorModel):
    """P4: the operator marks the handle's corners on the HUD (a still picture: the robot is held)
    and the system draws the box; while the drawn box looks off the handle by more than their
    tolerance they mark it again (at most twice more), the box being the mean of their marks. The
    system turns the box into bounds: its centre clicked (depth under it), its size at that
    depth. A confident operator also names the coverage model while doing so (the manual P4 -> P6
    path)."""
    extra = _think(st, op, rng) + 2.0  # two clicks
    bias = rng.normal(0, op.px_noise * PERSISTENCE, 4)  # how they misjudge this picture's corners
    f, centre, box = _seen_handle(st, op, rng, bias)
    if centre is None:
        return "operator found no handle", extra
    marks = [box]
    for _ in range(2):
        _f, _c, now = _seen_handle(st, op, rng, bias)  # the same picture, a fresh look
        drawn = np.mean(marks, axis=0)
        if now is None or np.hypot(*((drawn[:2] + drawn[2:]) / 2 - (now[:2] + now[2:]) / 2)) <= op.tolerance_px:
            break
        marks.append(now)
        extra += 2.0 + op.latency
    c0, r0, c1, r1 = np.mean(marks, axis=0)
    p = _click_to_world(st, (c0 + c1) / 2, (r0 + r1) / 2)
    if p is None:
        return "bounds click on no depth", extra
    depth = float(st.cell.to_base(p)[0] - 0.09)
    half_w = max(abs(c1 - c0) / 2 / f.focal * depth, 0.008)
    half_h = max(abs(r1 - r0) / 2 / f.focal * depth, 0.008)
    st.centre = p
    st.half = np.array([0.012, half_w, half_h])
    aspect = half_w / half_h
    if rng.random() < 0.5 and (aspect > 2.2 or aspect < 1 / 2.2):  # obvious shapes named at once
        st.model = "lever" if aspect > 1 else "bar"
    else:
        st.model = None
    return "ok", extra


def manual_mode(st: TrialState, rng, op: OperatorModel):
    """P5: the operator names the handle type from the picture."""
    extra = _think(st, op, rng) + 1.0
    f, centre, box = _seen_handle(st, op, rng)
    if box is None:
        return "operator found no handle", extra
    w, h = abs(box[2] - box[0]) + 1, abs(box[3] - box[1]) + 1
    judged = math.log(w / h) + rng.normal(0, op.angle_noise * 2)
    st.model = "lever" if judged > 0.47 else "bar" if judged < -0.47 else "knob"
    return "ok", extra


def manual_place(st: TrialState, rng, op: OperatorModel):
    """P6: the operator moves the nozzle (the tool keeps aiming at the bounds' centre, Fig. 4.8)
    until the HUD's tool reticle (the nozzle tip, drawn from the arm's kinematics) sits on its
    marker of the coverage start and the tool's range readout to the start shows zero. Both marks
    are overlays the system draws, so the glance renders no picture; the operator judges their
    positions with their own noise, acts on a glance ``latency`` old and eases off near the mark."""
    c = st.cell
    start = Judge.start_point(st)
    if start is None:
        return "no coverage plan", 0.0
    extra = _think(st, op, rng)
    steps = max(1, int(round(op.glance / 0.05)))
    aim = st.centre
    lag = int(round(op.latency / (0.05 * steps)))
    pending: list[tuple[np.ndarray, float]] = []
    fresh = math.sqrt(1 - PERSISTENCE**2)
    b_px, b_r = rng.normal(0, op.px_noise, 2), rng.normal()  # misjudgements drifting from glance to glance
    for _ in range(int(MODULE_TIMEOUT / (0.05 * steps))):
        mark = np.array(c.project(start)[:2])
        tip = np.array(c.project(c.nozzle)[:2])
        # the tool's range readout: how much nearer the door the start lies than the tip, read
        # against the tip's distance to the bounds (relative error height_noise)
        rng_err = float(c.to_base(start)[0] - c.to_base(c.nozzle)[0])
        reach = abs(float(c.to_base(st.centre)[0] - c.to_base(c.nozzle)[0]))
        if not np.all(np.isfinite(mark)) or not np.all(np.isfinite(tip)):
            return "coverage start out of view", extra
        b_px = PERSISTENCE * b_px + rng.normal(0, op.px_noise * fresh, 2)
        b_r = PERSISTENCE * b_r + rng.normal(0, fresh)
        pending.append((mark - tip + b_px, rng_err + b_r * op.height_noise * reach))
        if len(pending) <= lag:
            c.advance(steps)
            continue
        e, r_err = pending[-1 - lag]
        if np.all(np.abs(e) < op.tolerance_px) and abs(r_err) < op.tolerance_height * 0.5:
            c.hold()
            return "ok", extra + op.latency
        a = op.aggressiveness
        near = 0.5 if float(np.max(np.abs(e))) < 4 * op.tolerance_px else 1.0  # easing off near the mark
        v_left = -JOY_ARM * near * float(np.clip(a * e[0] / 40 + rng.normal(0, op.hand_noise), -1, 1))
        v_up = -JOY_ARM * near * float(np.clip(a * e[1] / 40 + rng.normal(0, op.hand_noise), -1, 1))
        v_fwd = JOY_ARM * near * float(np.clip(a * r_err / 0.1 + rng.normal(0, op.hand_noise * 0.5), -1, 1))
        c.reach((v_fwd, v_left, v_up), aim)
        c.advance(steps)
        if c.collisions:
            return JUDGE.collision(st), extra
    return "operator ran out of time", extra


def manual_cover(st: TrialState, rng, op: OperatorModel):
    """P7: the operator pushes the nozzle along the coverage loop (one joystick axis: progress
    along the bounded path, Fig. 4.8) with the spray on, and stops when they judge it done."""
    if st.centre is None or st.half is None:
        return "no coverage plan", 0.0
    pos, aims = coverage_path(st.centre, st.half, st.model or "knob", standoff=SPRAY_STANDOFF)
    extra = _think(st, op, rng)
    total = float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1)))
    believed = total * (1.0 + rng.normal(0, 0.3 * op.hand_noise))  # when they think they are round
    done = 0.0

    def joystick(dt):
        nonlocal done
        if done >= believed:
            return 0.0
        v = 0.06 * op.aggressiveness * float(np.clip(1 + rng.normal(0, 2 * op.hand_noise), 0.2, 2.0))
        done += v * dt
        return v * dt

    if not _follow(st, pos, aims, progress=joystick):
        return JUDGE.collision(st), extra
    return "ok", extra + op.latency


_MANUAL = {"P1": manual_target, "P2": manual_align, "P3": manual_track, "P4": manual_bounds, "P5": manual_mode,
           "P6": manual_place, "P7": manual_cover}
