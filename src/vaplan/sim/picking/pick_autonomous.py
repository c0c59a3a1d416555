"""The autonomous modules P1-P5 (thesis section 6.1): the robot's perception and the sliding-mode
controller (:class:`vaplan.control.BinPickingController`, Eq. 4.10-4.14) on the cell.

Each ``auto_*(mods, st, ctx, rng)`` returns a verdict (``"ok"`` or a fault's reason; with the
image-processing time as ``(verdict, seconds)``); the outcome detector judges what happened after.
Perception runs every :data:`PERCEPTION_PERIOD` seconds; between frames the robot predicts the
target from its own odometry (the target is static; its estimate is kept in world coordinates).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from vaplan.sim.picking import pick_judge as judge
from vaplan.sim.picking.pick_state import Estimate, TrialState
from vaplan.sim.picking.pick_world import CONTROL_DT, FINGER_LENGTH, IMAGING_HEIGHT

__all__ = ["AUTONOMOUS", "PERCEPTION_PERIOD", "PROCESSING_TIME", "MODULE_TIMEOUT", "controller",
           "close_and_lift", "wrap_half_pi", "return_to_imaging_pose", "HOME_SPEED", "HOME_ROLL_SPEED"]

#: Seconds between camera frames in the autonomous modules.
PERCEPTION_PERIOD = 1.0
#: Image-processing time of a stationary detection (P3), seconds (the ARNA pipeline's latency).
PROCESSING_TIME = 1.0
#: Give up after this long (a timeout is a hard fault).
MODULE_TIMEOUT = 20.0
#: The arm's speeds while returning to the imaging pose (m/s, rad/s).
HOME_SPEED, HOME_ROLL_SPEED = 0.2, 1.0


@lru_cache(maxsize=1)
def controller():
    """The cell's sliding-mode controller (one per process; it holds no state between calls)."""
    from vaplan.control import BinPickingController

    return BinPickingController(x_near_gain=0.05)


def wrap_half_pi(a: float) -> float:
    a = (a + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a <= -math.pi / 2 + 1e-12 else a


def _ensure_estimate(mods, st: TrialState, rng) -> str | None:
    """After a manual P1 the robot has no track: take the recognised target nearest the centre."""
    if st.estimate is not None:
        return None
    got = mods.eyes.select_nearest(st, rng)
    if got is None:
        return "target lost from view"
    r, n, f, depth = got
    st.estimate = mods.eyes.estimate_from(st, r, n, depth)
    obj = judge.object_of_region(f, r.mask)
    if obj is None or obj >= st.cell.scene.n_targets:
        return "wrong object"
    if st.target is None:
        st.target = obj
    return None


def auto_select(mods, st: TrialState, ctx, rng):
    """P3 autonomous: detect, recognise, take the target region nearest the image centre."""
    got = mods.eyes.select_nearest(st, rng)
    if got is None:
        return ("nothing recognised", PROCESSING_TIME)
    r, n, f, depth = got
    st.estimate = mods.eyes.estimate_from(st, r, n, depth)
    st.target = judge.object_of_region(f, r.mask)
    if st.target is None or st.target >= st.cell.scene.n_targets:
        return ("wrong object selected", PROCESSING_TIME)
    return ("ok", PROCESSING_TIME)


def _servo(mods, st: TrialState, rng, error, *, done, axes: str):
    """Closed loop: every control period the sliding-mode command for ``error()``; a frame every
    :data:`PERCEPTION_PERIOD` s updates the estimate. Returns a verdict."""
    c = st.cell
    ctrl = controller()
    per = max(1, int(round(PERCEPTION_PERIOD / CONTROL_DT)))
    t0 = c.time
    k = 0
    while c.time - t0 < MODULE_TIMEOUT:
        if k % per == 0:
            if not mods.eyes.track(st, rng):
                return "target lost from view"
        k += 1
        ex, ey, ez, eth = error()
        if done(ex, ey, ez, eth):
            return "ok"
        cmd = ctrl.command(ex if "x" in axes else 0.0, ey if "y" in axes else 0.0,
                           ez if "z" in axes else 0.0, eth if "r" in axes else 0.0)
        c.command(cmd.vx, cmd.vy, cmd.vz, cmd.wz)
        c.advance()
        if judge.bad_contact(st):
            return None  # the outcome detector reports it
    return "timeout"


def _cam_error(st: TrialState):
    c = st.cell
    est = st.estimate
    x, y, z, r = c.pose
    dx, dy = est.xy[0] - x, est.xy[1] - y
    cr, sr = math.cos(r), math.sin(r)
    u, v = cr * dx + sr * dy, -sr * dx + cr * dy
    return u, v


def auto_xy(mods, st: TrialState, ctx, rng):
    """P1 autonomous: centre the camera (and gripper axis) over the tracked target."""
    bad = _ensure_estimate(mods, st, rng)
    if bad:
        return bad

    def error():
        u, v = _cam_error(st)
        return u, -v, 0.0, 0.0  # controller's y is the image-down axis (Eq. 4.11's sign)

    out = _servo(mods, st, rng, error, done=lambda ex, ey, ez, et: math.hypot(ex, ey) < 0.004, axes="xy")
    return out or "ok"


def auto_roll(mods, st: TrialState, ctx, rng):
    """P2 autonomous: turn the gripper so the fingers close across the target's short side."""
    bad = _ensure_estimate(mods, st, rng)
    if bad:
        return bad

    def error():
        a = st.estimate.angle
        e = 0.0 if a is None else wrap_half_pi(a - st.cell.pose[3])
        return 0.0, 0.0, 0.0, e

    out = _servo(mods, st, rng, error, done=lambda ex, ey, ez, et: abs(et) < math.radians(3.0), axes="r")
    return out or "ok"


def _grasp_height(est: Estimate) -> float:
    h = max(0.0, est.top - est.table)
    return est.table + max(0.25 * h, 0.005) + FINGER_LENGTH


def auto_height(mods, st: TrialState, ctx, rng):
    """P4 autonomous: lower the gripper until the fingertips are at a quarter of the target's height."""
    bad = _ensure_estimate(mods, st, rng)
    if bad:
        return bad

    def error():
        return 0.0, 0.0, _grasp_height(st.estimate) - st.cell.pose[2], 0.0

    out = _servo(mods, st, rng, error, done=lambda ex, ey, ez, et: abs(ez) < 0.003, axes="z")
    return out or "ok"


def close_and_lift(st: TrialState, *, close_wait: float, lift_speed: float, lift: float = 0.10):
    """Close the gripper, wait ``close_wait`` s, lift ``lift`` m at ``lift_speed``, hold 0.5 s."""
    c = st.cell
    c.hold()
    c.set_gripper(True)
    c.advance(max(1, int(round(close_wait / CONTROL_DT))))
    c.command(0.0, 0.0, lift_speed, 0.0)
    c.advance(max(1, int(round(lift / lift_speed / CONTROL_DT))))
    c.hold()
    c.advance(int(round(0.5 / CONTROL_DT)))  # hold the lifted object


def auto_grasp(mods, st: TrialState, ctx, rng):
    """P5 autonomous: open (already open), close, lift 10 cm, hold 0.5 s."""
    if st.target is None:
        bad = _ensure_estimate(mods, st, rng)
        if bad:
            return bad
    close_and_lift(st, close_wait=0.6, lift_speed=0.2)
    return "ok"


#: Subtask -> autonomous module.
AUTONOMOUS = {"P1": auto_xy, "P2": auto_roll, "P3": auto_select, "P4": auto_height, "P5": auto_grasp}


def return_to_imaging_pose(st: TrialState) -> float:
    """Bring the arm of trial state ``st`` back to the imaging pose (gripper open, up to the imaging
    height, roll back to 0, then across to the centre) in the simulator; forget the trial's target
    and track (the pick starts again). Returns the simulated seconds it took."""
    cell = st.cell
    t0 = cell.time
    cell.set_gripper(False)
    cell.hold()
    cell.advance(max(1, int(round(0.5 / CONTROL_DT))))

    def servo(axis: int, goal: float, speed: float, tol: float) -> None:
        for _ in range(int(60.0 / CONTROL_DT)):
            err = goal - cell.pose[axis]
            if abs(err) <= tol:
                break
            v = max(-speed, min(speed, 4.0 * err))
            cmd = [0.0, 0.0, 0.0, 0.0]
            cmd[axis] = v
            cell.command(*cmd)
            cell.advance(1)

    servo(2, IMAGING_HEIGHT, HOME_SPEED, 2e-3)
    servo(3, 0.0, HOME_ROLL_SPEED, 1e-2)
    servo(0, 0.0, HOME_SPEED, 2e-3)  # roll 0: the camera frame is the world frame
    servo(1, 0.0, HOME_SPEED, 2e-3)
    cell.hold()
    cell.advance(max(1, int(round(0.5 / CONTROL_DT))))  # what fell settles
    # the pick starts again from the scene as it now lies: the outcome detector's reference too
    n_obj = len(cell.scene.objects)
    cell.initial_z = np.array([cell.object_position(i)[2] for i in range(n_obj)])
    cell.initial_xy = np.array([cell.object_position(i)[:2] for i in range(n_obj)])
    st.target = st.estimate = st.operator = None
    st.lifted = False
    return cell.time - t0
