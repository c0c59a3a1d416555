"""Switching functions (Eq. 4.10-4.19) and closed-loop runs on the kinematic simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan.control import (
    INJURY_THRESHOLD_J,
    V_LIM,
    BinPickingController,
    DisinfectionArmController,
    DisinfectionBaseController,
    check_kinetic_energy,
    kinetic_energy,
)
from vaplan.control.plant import RGBD_NOISE, simulate_arm, simulate_base
from vaplan.errors import InputError


def test_v_lim_and_energy_check():
    assert V_LIM == 0.40
    assert kinetic_energy([0.4, 0, 0], 5.0) == pytest.approx(0.4)
    assert check_kinetic_energy(12.0) < INJURY_THRESHOLD_J
    with pytest.raises(InputError, match="1.0 J"):
        check_kinetic_energy(12.5)
    with pytest.raises(InputError):
        BinPickingController(moving_mass=20.0)
    with pytest.raises(InputError):
        DisinfectionBaseController(moving_mass=13.0)


def test_switching_functions_match_the_thesis():
    c = BinPickingController()
    assert c.sigma_x(0.06) == 0.05 and c.sigma_x(0.05) == 0.0  # Eq. 4.10
    assert c.sigma_y(0.26) == -0.01 and c.sigma_y(0.25) == -0.05  # Eq. 4.11
    assert c.sigma_z(-0.3) == 0.01 and c.sigma_z(0.1) == 0.05  # Eq. 4.12
    assert c.sigma_theta(math.radians(20)) == pytest.approx(math.radians(10))  # Eq. 4.13
    assert c.sigma_theta(math.radians(10)) == pytest.approx(math.radians(5))
    b = DisinfectionBaseController()
    assert b.sigma_x(0.4, 0.7) == pytest.approx(0.5 * 0.015 * V_LIM)  # Eq. 4.15-4.17
    assert b.sigma_x(0.1, 0.5) == pytest.approx(0.15 * 0.01 * V_LIM)
    assert b.sigma_x(0.1, 0.2) == 0.0
    assert b.sigma_y(0, 0.06) == pytest.approx(0.25 * V_LIM) and b.sigma_y(0, 0.05) == 0.0  # Eq. 4.18
    assert b.sigma_theta(0.1, 0.2) == pytest.approx(0.15 * V_LIM) and b.sigma_theta(0.3, 0.1) == 0.0


def test_command_values_eq_4_14():
    c = BinPickingController()
    cmd = c.command(0.10, 0.10, 0.10, 0.0)
    # V_LIM * sigma * e_cm: x 0.4*0.05*10 = 0.2, y 0.4*(-0.05)*10 = -0.2, z 0.2 -> norm 0.346 < V_LIM
    assert (cmd.vx, cmd.vy, cmd.vz) == pytest.approx((0.2, -0.2, 0.2))
    assert cmd.kinetic_energy == pytest.approx(0.5 * 5.0 * 0.12)
    with pytest.raises(InputError):
        c.command(float("nan"), 0, 0, 0)
    assert isinstance(DisinfectionArmController(), BinPickingController)


@settings(max_examples=200, deadline=None)
@given(*[st.floats(-5, 5) for _ in range(4)])
def test_never_faster_than_v_lim(ex, ey, ez, et):
    cmd = BinPickingController().command(ex, ey, ez, et)
    assert cmd.speed <= V_LIM + 1e-12
    assert cmd.kinetic_energy < INJURY_THRESHOLD_J
    assert abs(cmd.wz) <= math.radians(10) + 1e-12
    b = DisinfectionBaseController().command(ex, ey, ey + 0.1 * ez, ey - 0.1 * ez)
    assert b.speed <= V_LIM + 1e-12 and b.kinetic_energy < INJURY_THRESHOLD_J


@pytest.mark.parametrize(
    "noise,latency,disturbance",
    [
        (None, 0.0, None),
        (RGBD_NOISE, 0.1, None),
        (RGBD_NOISE, 0.2, (0.003, -0.003, 0.002, 0.0)),
        ({k: 2 * v for k, v in RGBD_NOISE.items()}, 0.1, lambda t: (0.01 * math.sin(t), 0, 0, 0)),
    ],
)
def test_arm_closed_loop_converges_within_tolerance(noise, latency, disturbance):
    start = (0.15, -0.35, 0.40, 1.3)
    run = simulate_arm(
        BinPickingController(), start=start, duration=25.0, latency=latency, noise=noise,
        disturbance=disturbance, seed=7,
    )
    last = run.state[-30:]  # final second
    err = np.abs(run.target - last).max(axis=0)
    assert err[0] <= 0.05 + 0.012  # Eq. 4.10's 5 cm dead band
    assert err[1] <= 0.01 and err[2] <= 0.01
    assert math.degrees(err[3]) <= 3.0
    assert run.max_speed <= V_LIM + 1e-12
    assert run.max_kinetic_energy < INJURY_THRESHOLD_J


def test_tighter_x_gain_removes_the_dead_band():
    run = simulate_arm(
        BinPickingController(x_near_gain=0.05), start=(0.15, 0.1, 0.1, 0.2), duration=15.0,
        noise=RGBD_NOISE, seed=1,
    )
    assert abs(run.state[-1, 0]) < 0.01


def test_base_closed_loop_reaches_standoff_and_aligns():
    for noise in (None, {"x": 0.01, "depth": 0.008}):
        run = simulate_base(
            DisinfectionBaseController(), start=(0.3, 2.0, 0.3), duration=20.0, latency=0.1,
            noise=noise, disturbance=(0.0, 0.0, 0.005), seed=3,
        )
        x, d, phi = run.state[-1]
        assert abs(d - 0.5) <= 0.05 + 0.02  # Eq. 4.18's 5 cm dead band
        assert abs(math.degrees(phi)) < 3.0  # δH proxy alignment, Eq. 4.19 / 4.24
        assert abs(x) < 0.22  # lateral error only corrected while |ey| > 25 cm (Eq. 4.17)
        assert run.max_speed <= V_LIM + 1e-12


def test_sim_bad_arguments():
    with pytest.raises(InputError):
        simulate_arm(BinPickingController(), start=(0, 0, 0, 0), dt=0)
