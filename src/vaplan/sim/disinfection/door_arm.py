"""The disinfection robot's point-to-point arm motions, timed like ARNA's (docs/disinfection_cell.md,
"Time"): a joint-space goal from the robot's own inverse kinematics, a sampling-based plan of the
way there, a time-parameterised trajectory at the arm's joint limits, executed in the physics, and
settling until the nozzle is still.

ARNA's arm is a Kinova Gen3 7-DOF driven through Kinova's ROS Kortex stack (thesis section 4.1);
its MoveIt configuration (``ros_kortex``'s ``gen3_move_it_config``) gives the limits used here:

- :data:`JOINT_VMAX`, :data:`JOINT_AMAX`: ``7dof/default_joint_limits.yaml`` (0.86 rad/s and
  0.3 rad/s^2 on every joint);
- :data:`VELOCITY_SCALING`: ``joint_limits.yaml``'s ``default_velocity_scaling_factor`` and
  ``default_acceleration_scaling_factor`` (0.1, "for beginners, we downscale"): what a plan
  executes at unless the request asks for more (the thesis says nothing of raising them);
- :data:`PLANNER_RESOLUTION`: ``ompl_planning.yaml``'s ``longest_valid_segment_fraction`` 0.005
  of the joint space's extent between collision checks, the default planner RRT-Connect.

The planner here is a real RRT-Connect in the robot's joint space against the cell's MuJoCo
geometry (door, wall, handle, clutter, the robot's own base); its time is the number of collision
checks it made times :data:`CHECK_S` plus :data:`PLAN_OVERHEAD_S`, the planning pipeline's fixed
cost. Both are our estimates for ARNA's on-board computer (the thesis gives neither): MoveIt's
FCL checks of a seven-link arm against an octomap of the depth cloud take on the order of 0.1-1 ms
each on a laptop-class CPU, and a ``move_group`` request (scene update, planning, smoothing,
time parameterisation) about a second for a free-space goal.
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.sim.disinfection.door_state import TrialState

__all__ = ["JOINT_VMAX", "JOINT_AMAX", "VELOCITY_SCALING", "PLANNER_RESOLUTION", "CHECK_S", "PLAN_OVERHEAD_S",
           "SETTLE_SPEED", "STOW", "trajectory_time", "trajectory", "solve_ik", "plan_path", "move_arm", "ArmMove"]

#: The Gen3's joint velocity and acceleration limits in ARNA's MoveIt configuration (rad/s, rad/s^2).
JOINT_VMAX, JOINT_AMAX = 0.86, 0.3
#: MoveIt's default velocity and acceleration scaling in that configuration.
VELOCITY_SCALING = 0.1
#: Collision checks every this fraction of the joint space's extent along a motion (OMPL's
#: ``longest_valid_segment_fraction``).
PLANNER_RESOLUTION = 0.005
#: Seconds per collision check and the planning request's fixed cost on ARNA's computer (our
#: estimates: see the module docstring).
CHECK_S, PLAN_OVERHEAD_S = 0.5e-3, 1.0
#: The motion has settled when the nozzle's true speed stays below this (m/s) for
#: :data:`SETTLE_PERIODS` control periods; at most :data:`SETTLE_MAX` s.
SETTLE_SPEED, SETTLE_PERIODS, SETTLE_MAX = 0.005, 2, 3.0
#: The arm's travel pose (folded beside the mast, out of the camera's picture): where a trial
#: starts and a reset parks it.
STOW = np.array([0.0, -2.0, 2.6, 0.4, 0.0, 0.0])
_LO = np.array([-1.6, -2.2, -2.6, -2.2, -2.8, -3.1])
_HI = np.array([1.6, 1.2, 2.6, 2.2, 2.8, 3.1])
_JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")


def _limits() -> tuple[float, float]:
    return JOINT_VMAX * VELOCITY_SCALING, JOINT_AMAX * VELOCITY_SCALING


def trajectory_time(dq) -> float:
    """Seconds of the time-optimal synchronised trapezoidal profile for the joint displacement
    ``dq`` (rad) under the scaled limits: the slowest joint's trapezoid (a triangle when it never
    reaches the velocity limit); every joint follows the same normalised profile."""
    v, a = _limits()
    d = float(np.max(np.abs(np.asarray(dq, float)))) if np.size(dq) else 0.0
    if d <= 0.0:
        return 0.0
    if d < v * v / a:  # triangular: never at the velocity limit
        return 2.0 * math.sqrt(d / a)
    return d / v + v / a


def trajectory(q0, q1, dt: float) -> np.ndarray:
    """Set points every ``dt`` s along the synchronised profile from ``q0`` to ``q1`` (the last one
    ``q1``); empty when they coincide."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    T = trajectory_time(q1 - q0)
    if T <= 0:
        return np.zeros((0, len(q0)))
    v, a = _limits()
    d = float(np.max(np.abs(q1 - q0)))
    t = np.minimum(np.arange(1, max(1, math.ceil(T / dt - 1e-9)) + 1) * dt, T)
    if d < v * v / a:
        vp, ta = math.sqrt(d * a), math.sqrt(d / a)
    else:
        vp, ta = v, v / a
    s = np.where(t < ta, 0.5 * a * t * t,
                 np.where(t < T - ta, 0.5 * a * ta * ta + vp * (t - ta), d - 0.5 * a * (T - t) ** 2))
    return q0 + np.clip(s / d, 0.0, 1.0)[:, None] * (q1 - q0)


class _Checker:
    """Collision checks of arm configurations against the cell's geometry on a scratch copy of the
    simulator state (the base where it is); counts them."""

    def __init__(self, cell) -> None:
        self.cell = cell
        mj = cell.mujoco
        self.d = mj.MjData(cell.model)
        self.d.qpos[:] = cell.data.qpos
        self.checks = 0
        self._adr = [cell._qadr[n] for n in _JOINTS]

    def free(self, q) -> bool:
        c, d = self.cell, self.d
        self.checks += 1
        d.qpos[self._adr] = q
        c.mujoco.mj_fwdPosition(c.model, d)
        for k in range(d.ncon):
            con = d.contact[k]
            g1, g2 = int(con.geom1), int(con.geom2)
            if con.dist < 0.01 and ((g1 in c._robot and g2 in c._env) or (g2 in c._robot and g1 in c._env)):
                return False
        return True

    def segment(self, qa, qb) -> bool:
        step = PLANNER_RESOLUTION * float(np.max(_HI - _LO))
        n = max(1, int(math.ceil(float(np.max(np.abs(qb - qa))) / step)))
        return all(self.free(qa + (qb - qa) * (k / n)) for k in range(1, n + 1))


def plan_path(cell, q0, q1, *, rng=None, max_iter: int = 400) -> tuple[list[np.ndarray] | None, int]:
    """RRT-Connect from ``q0`` to ``q1`` in the arm's joint space against the cell's geometry:
    ``(waypoints, collision checks)``, waypoints None when no path was found within ``max_iter``
    extensions. The direct connection is tried first, as RRT-Connect's first CONNECT does in free
    space."""
    chk = _Checker(cell)
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    if chk.segment(q0, q1):
        return [q0, q1], chk.checks
    rng = rng or np.random.default_rng(0)
    step = 0.3
    trees = [[(q0, -1)], [(q1, -1)]]

    def nearest(tree, q):
        return int(np.argmin([float(np.linalg.norm(p - q)) for p, _ in tree]))

    def extend(tree, q):
        k = nearest(tree, q)
        p = tree[k][0]
        d = q - p
        n = float(np.linalg.norm(d))
        new = q if n <= step else p + d * (step / n)
        if chk.segment(p, new):
            tree.append((new, k))
            return len(tree) - 1, n <= step
        return None, False

    def path(tree, k):
        out = []
        while k >= 0:
            out.append(tree[k][0])
            k = tree[k][1]
        return out

    for _ in range(max_iter):
        sample = q1 if rng.random() < 0.1 else rng.uniform(_LO, _HI)
        a, b = trees
        ka, _ = extend(a, sample)
        if ka is not None:
            target = a[ka][0]
            while True:  # CONNECT: extend the other tree towards the new node until blocked
                kb, reached = extend(b, target)
                if kb is None:
                    break
                if reached:
                    pa, pb = path(a, ka), path(b, kb)
                    way = pa[::-1] + pb if a is trees[0] else pb[::-1] + pa
                    return way, chk.checks
        trees.reverse()
    return None, chk.checks


def solve_ik(cell, goal, aim, q0=None, *, iterations: int = 60) -> np.ndarray:
    """Joint positions putting the nozzle (as the robot's kinematics has it: its encoders' offsets
    included) at ``goal`` and pointing it at ``aim`` (world, odometry), by damped least squares on a
    scratch copy of the simulator state, starting from ``q0`` (the arm's set point)."""
    mj = cell.mujoco
    d = mj.MjData(cell.model)
    d.qpos[:] = cell.data.qpos
    adr = [cell._qadr[n] for n in _JOINTS]
    dof = [cell._dof[n] for n in _JOINTS]
    off = np.asarray(cell.scene.joint_offsets, float)
    q = np.array(cell.arm_set if q0 is None else q0, float)
    # the goal in the simulator's world: the robot computes in its odometry's, the Jacobian is the simulator's
    g_sim = _odom_to_sim(cell, np.asarray(goal, float))
    a_sim = _odom_to_sim(cell, np.asarray(aim, float))
    jacp = np.zeros((3, cell.model.nv))
    jacr = np.zeros((3, cell.model.nv))
    for _ in range(iterations):
        d.qpos[adr] = q + off
        mj.mj_kinematics(cell.model, d)
        mj.mj_comPos(cell.model, d)
        p = d.site_xpos[cell._site].copy()
        axis = d.site_xmat[cell._site].reshape(3, 3)[:, 0]
        e = g_sim - p
        want = a_sim - p
        n = float(np.linalg.norm(want))
        rot = np.cross(axis, want / n) if n > 1e-6 else np.zeros(3)
        if float(np.linalg.norm(e)) < 1e-3 and float(np.linalg.norm(rot)) < 1e-2:
            break
        mj.mj_jacSite(cell.model, d, jacp, jacr, cell._site)
        A = np.vstack([jacp[:, dof], 0.3 * jacr[:, dof]])
        b = np.concatenate([e, 0.3 * rot])
        dq = A.T @ np.linalg.solve(A @ A.T + 0.01 * np.eye(6), b)
        nq = float(np.linalg.norm(dq))
        if nq > 0.3:
            dq *= 0.3 / nq
        q = np.clip(q + dq, _LO, _HI)
    return q


def _odom_to_sim(cell, p) -> np.ndarray:
    """A world point as the robot's odometry has it -> the simulator's world (where its base truly is)."""
    b = cell.to_base(p)
    x, y, yaw = cell.base_pose_true
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * b[0] - s * b[1], y + s * b[0] + c * b[1], b[2]])


class ArmMove:
    """What one planned arm motion took: planning, execution and settling seconds, the planner's
    collision checks, whether it got there (False: no plan, or a collision on the way)."""

    __slots__ = ("plan_s", "move_s", "settle_s", "checks", "ok")

    def __init__(self) -> None:
        self.plan_s = self.move_s = self.settle_s = 0.0
        self.checks = 0
        self.ok = False

    @property
    def seconds(self) -> float:
        return self.plan_s + self.move_s + self.settle_s


def move_arm(st: TrialState, q_goal, *, rng=None) -> ArmMove:
    """Plan, execute and settle a joint-space motion of the arm to ``q_goal``: the planner's time
    passes with the arm holding still, the trajectory's set points go to the joint servos every
    control period, then the physics runs until the nozzle is still (:data:`SETTLE_SPEED`)."""
    from vaplan.sim.disinfection.door_world import CONTROL_DT

    c = st.cell
    out = ArmMove()
    c.hold()
    c.aim = None
    q0 = c.arm_set.copy()
    q_goal = np.clip(np.asarray(q_goal, float), _LO, _HI)
    way, out.checks = plan_path(c, q0, q_goal, rng=rng)
    out.plan_s = PLAN_OVERHEAD_S + CHECK_S * out.checks
    t0 = c.time
    c.advance(max(1, int(round(out.plan_s / CONTROL_DT))))
    out.plan_s = c.time - t0
    if way is None:
        return out
    t0 = c.time
    for qa, qb in zip(way[:-1], way[1:], strict=True):
        for q in trajectory(qa, qb, CONTROL_DT):
            c.arm_set = q
            c.advance(1)
            if c.collisions:
                out.move_s = c.time - t0
                return out
    out.move_s = c.time - t0
    t0 = c.time
    still = 0
    while c.time - t0 < SETTLE_MAX and still < SETTLE_PERIODS:
        c.advance(1)
        still = still + 1 if c.nozzle_speed_true() < SETTLE_SPEED else 0
    out.settle_s = c.time - t0
    out.ok = not c.collisions
    return out
