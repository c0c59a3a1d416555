"""The disinfection robot's motions shared by its modules and recoveries: the nozzle servo and the
coverage-path follower (Eq. 4.25's near-region law), turning and waiting, the reset and the back-off
after a fault, and the camera-to-world transform.
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.control import V_LIM
from vaplan.sim.disinfection.door_state import MODULE_TIMEOUT, TrialState
from vaplan.sim.disinfection.door_world import CAMERA_HEIGHT, DoorCell

__all__ = ["reset", "back_off", "ready_arm", "servo_nozzle", "follow", "turn_base", "run_for", "cam_to_world", "JOY_BASE", "JOY_YAW",
           "JOY_ARM"]

#: The operators' joystick at full deflection: base m/s and rad/s, nozzle m/s.
JOY_BASE, JOY_YAW, JOY_ARM = 0.25, math.radians(20.0), 0.08


def reset(st: TrialState) -> float:
    """Park the arm in its travel pose (planned, executed and settled:
    :func:`~vaplan.sim.disinfection.door_arm.move_arm`) and drive back to the trial's start pose;
    return the seconds."""
    from vaplan.sim.disinfection.door_arm import STOW, move_arm

    c = st.cell
    t0 = c.time
    c.hold()
    c.advance(10)  # 0.5 s: stop, spray off
    c.collisions.clear()
    if not move_arm(st, STOW).ok:
        c.stow_arm()  # no way found, or a contact on the way: the arm is parked by hand
    st.stowed = True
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
    return c.time - t0

def ready_arm(st: TrialState) -> None:
    """Unfold a stowed arm to its ready pose (nozzle forward below the camera), planned, executed
    and settled: the first module of a trial, and the first after a reset, begins so."""
    from vaplan.sim.disinfection.door_arm import move_arm
    from vaplan.sim.disinfection.door_world import READY

    if not st.stowed:
        return
    st.stowed = False
    if not move_arm(st, READY).ok:
        st.cell.home_arm()

def back_off(st: TrialState) -> float:
    """Stop the spray and pull the nozzle 8 cm back from the door (the recovery of a failure that
    continues at an earlier node), then let go of the aim point: kept, the arm would go on turning
    the tool towards that world point while the base drives, winding the wrist onto its limits;
    return the seconds."""
    c = st.cell
    t0 = c.time
    c.hold()
    goal = c.nozzle - np.array([0.08 * math.cos(c.base_pose[2]), 0.08 * math.sin(c.base_pose[2]), 0.0])
    servo_nozzle(st, goal, c.nozzle + 0.3 * c.nozzle_axis, tol=0.01, timeout=3.0)
    c.hold()
    c.aim = None  # the arm holds its joints: the next node may drive the base (P1, P2 -> P3; P4 -> P2)
    c.collisions.clear()
    return c.time - t0 + 0.5

def cam_to_world(cell: DoorCell, p_cam) -> np.ndarray:
    x, y, z = (float(v) for v in p_cam)
    return cell.to_world([0.09 + z, -x, CAMERA_HEIGHT + y])

def run_for(st: TrialState, seconds: float) -> None:
    st.cell.advance(max(1, int(round(seconds / 0.05))))

def servo_nozzle(st: TrialState, goal: np.ndarray, aim: np.ndarray, *, tol: float = 0.008,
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

def follow(st: TrialState, pos: np.ndarray, aims: np.ndarray, *, speed: float = 0.05,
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

def turn_base(st: TrialState, angle: float) -> None:
    """Turn the base on the spot by ``angle`` (rad) at full joystick, then hold."""
    c = st.cell
    for _ in range(int(round(abs(angle) / JOY_YAW / 0.05))):
        c.drive(0.0, 0.0, math.copysign(JOY_YAW, angle))
        c.advance(1)
    c.hold()
    c.advance(4)
