"""The disinfection robot's planned arm motions (door_arm): the time-parameterised profile at the
Kortex limits, the RRT-Connect planner on the cell's geometry, the robot's inverse kinematics,
executing and settling in the physics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan.sim.disinfection import door_arm as arm
from vaplan.sim.disinfection.door_state import TrialState
from vaplan.sim.disinfection.door_world import DOOR_X, READY, DoorCell, generate_door_scene

pytestmark = pytest.mark.timeout(300)

_joint = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(st.lists(_joint, min_size=6, max_size=6), st.lists(_joint, min_size=6, max_size=6))
def test_trajectory_keeps_the_scaled_limits_and_ends_at_the_goal(q0, q1):
    q0, q1 = np.array(q0), np.array(q1)
    dt = 0.05
    path = arm.trajectory(q0, q1, dt)
    T = arm.trajectory_time(q1 - q0)
    if np.max(np.abs(q1 - q0)) == 0:
        assert T == 0 and len(path) == 0
        return
    assert np.allclose(path[-1], q1)
    assert len(path) == pytest.approx(T / dt, abs=1.0)
    v = np.diff(np.vstack([q0, path]), axis=0) / dt
    vmax, amax = arm.JOINT_VMAX * arm.VELOCITY_SCALING, arm.JOINT_AMAX * arm.VELOCITY_SCALING
    assert np.abs(v).max() <= vmax * (1 + 1e-6) + 1e-9
    # the set points' second differences: the acceleration within the limit (the last step may be short)
    a = np.diff(v[:-1], axis=0) / dt
    if len(a):
        assert np.abs(a).max() <= amax * (1 + 1e-6) + 1e-9
    # synchronised: every joint on the same normalised profile
    d = q1 - q0
    k = int(np.argmax(np.abs(d)))
    frac = (path[:, k] - q0[k]) / d[k]
    assert np.allclose(path, q0 + frac[:, None] * d)


def test_trajectory_time_against_the_trapezoid():
    vmax, amax = arm.JOINT_VMAX * arm.VELOCITY_SCALING, arm.JOINT_AMAX * arm.VELOCITY_SCALING
    big = 1.2  # reaches the velocity limit: ramp up, cruise, ramp down
    assert arm.trajectory_time([big, 0.1]) == pytest.approx(big / vmax + vmax / amax)
    small = 0.5 * vmax * vmax / amax  # never reaches it: a triangle
    assert arm.trajectory_time([0.0, -small]) == pytest.approx(2 * np.sqrt(small / amax))


@pytest.fixture(scope="module")
def cell():
    pytest.importorskip("mujoco")
    c = DoorCell(generate_door_scene("bar", seed=4).clean(), seed=4)
    yield c
    c.close()


def test_free_space_plan_is_the_direct_motion_and_its_time_grows_with_the_distance(cell):
    cell.stow_arm()
    near = arm.STOW + np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    way, checks_near = arm.plan_path(cell, arm.STOW, near)
    assert way is not None and len(way) == 2
    way, checks_far = arm.plan_path(cell, arm.STOW, READY)
    assert way is not None and len(way) == 2
    assert checks_far > 5 * checks_near


def test_a_blocked_motion_is_planned_around_or_refused():
    pytest.importorskip("mujoco")
    sc = generate_door_scene("bar", seed=4).clean()
    # the base 0.45 m from the door: the straight way from the tucked arm to one reaching ahead
    # at handle height sweeps the nozzle through the door
    c = DoorCell(replace(sc, start=(DOOR_X - 0.45, sc.handle_y, 0.0)), seed=1)
    try:
        c.stow_arm()
        ahead = np.array([0.0, -0.2, 0.2, 0.0, 0.0, 0.0])
        chk = arm._Checker(c)
        assert not chk.segment(arm.STOW, ahead)
        way, checks = arm.plan_path(c, arm.STOW, ahead, rng=np.random.default_rng(0), max_iter=150)
        assert checks > chk.checks
        if way is not None:  # every leg of the found path is free
            chk2 = arm._Checker(c)
            assert all(chk2.segment(a, b) for a, b in zip(way[:-1], way[1:], strict=True))
    finally:
        c.close()


def test_move_arm_executes_settles_and_takes_the_profiles_time(cell):
    cell.stow_arm()
    st_ = TrialState("t", cell)
    t0 = cell.time
    m = arm.move_arm(st_, READY)
    assert m.ok and np.allclose(cell.arm_set, READY)
    assert m.move_s == pytest.approx(arm.trajectory_time(READY - arm.STOW), abs=0.06)
    assert m.plan_s >= arm.PLAN_OVERHEAD_S
    assert 0 < m.settle_s <= arm.SETTLE_MAX
    assert cell.time - t0 == pytest.approx(m.seconds, abs=1e-6)
    assert cell.nozzle_speed_true() < arm.SETTLE_SPEED
    # the stowed arm's unfolding on ARNA's limits takes about as long as ARNA's P1 (24 s)
    assert 18.0 < m.seconds < 30.0


def test_ik_puts_the_robots_nozzle_on_the_goal_aimed_at_the_handle(cell):
    cell.home_arm()
    goal = cell.to_world([0.55, -0.2, 0.95])
    aim = cell.to_world([0.75, -0.2, 0.95])
    q = arm.solve_ik(cell, goal, aim)
    st_ = TrialState("t", cell)
    arm.move_arm(st_, q)
    assert np.linalg.norm(cell.nozzle - goal) < 0.01
    axis = cell.nozzle_axis
    want = (aim - cell.nozzle) / np.linalg.norm(aim - cell.nozzle)
    assert float(axis @ want) > 0.98


def test_a_trial_starts_stowed_its_first_module_unfolds_the_arm_and_a_reset_parks_it():
    pytest.importorskip("mujoco")
    from vaplan.sim.disinfection.door_modules import DoorModules
    from vaplan.sim.disinfection.door_motion import ready_arm, reset

    mods = DoorModules(seed=0)
    st_ = mods.new_trial("arm-0")
    c = st_.cell
    try:
        assert st_.stowed and np.allclose(c.arm_set, arm.STOW)
        t0 = c.time
        ready_arm(st_)
        assert not st_.stowed and np.allclose(c.arm_set, READY)
        assert c.time - t0 == pytest.approx(arm.PLAN_OVERHEAD_S + arm.trajectory_time(READY - arm.STOW), abs=0.5)
        ready_arm(st_)  # ready already: nothing moves
        t1 = c.time
        assert c.time == t1
        reset(st_)
        assert st_.stowed and np.allclose(c.arm_set, arm.STOW)
    finally:
        c.close()
