"""Kinematic closed-loop simulation with RGB-D measurement noise, latency and disturbances.

The plant integrates the commanded velocity (plus a disturbance velocity) exactly: a velocity-
controlled arm (Fig. 4.15) or omnidirectional base. The controller sees errors computed from the
state ``latency`` seconds ago plus Gaussian noise, at the camera rate ``1 / dt``.

Example
-------
>>> from vaplan.control import BinPickingController
>>> from vaplan.control.plant import simulate_arm
>>> run = simulate_arm(BinPickingController(), start=(0.1, -0.08, 0.35, 0.6), duration=15.0, seed=0)
>>> run.max_speed <= 0.40 + 1e-12
True
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from vaplan._checks import check_number
from vaplan.control.sliding import BinPickingController, DisinfectionBaseController

__all__ = ["Trajectory", "RGBD_NOISE", "simulate_arm", "simulate_base"]

#: Noise levels of an RGB-D camera at ~0.5 m as used in the tests: image-plane position (m),
#: depth (m), grasp angle (rad). A RealSense D4xx has ~1-2 mm depth RMS at 0.5 m; a centroid
#: from a segmented patch jitters by a few pixels (~2-3 mm); the box angle by 1-2 degrees.
RGBD_NOISE: dict[str, float] = {"xy": 0.003, "z": 0.002, "theta": math.radians(1.5)}

# camera-frame error = sign * (target - state) in the arm frame (camera y against arm y)
_ARM_SIGN = np.array([1.0, -1.0, 1.0, 1.0])


@dataclass(frozen=True)
class Trajectory:
    """A closed-loop run: times, true states, commands, measured errors, energies."""

    t: np.ndarray
    state: np.ndarray
    command: np.ndarray
    measured: np.ndarray
    speed: np.ndarray
    kinetic_energy: np.ndarray
    target: np.ndarray

    @property
    def final_error(self) -> np.ndarray:
        """Absolute target - state at the end (angles wrapped to (-pi/2, pi/2] for the arm)."""
        e = self.target - self.state[-1]
        return np.abs(e)

    @property
    def max_speed(self) -> float:
        return float(self.speed.max())

    @property
    def max_kinetic_energy(self) -> float:
        return float(self.kinetic_energy.max())


def _wrap(a: float) -> float:
    a = (a + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a <= -math.pi / 2 + 1e-12 else a


def _disturb(d, t: float, n: int) -> np.ndarray:
    if d is None:
        return np.zeros(n)
    if callable(d):
        return np.asarray(d(t), np.float64)
    return np.asarray(d, np.float64)


def _check_times(dt: float, duration: float, latency: float, place: str) -> None:
    check_number(dt, "dt", low=0, low_open=True, place=place)
    check_number(duration, "duration", low=0, low_open=True, place=place)
    check_number(latency, "latency", low=0, place=place)


def simulate_arm(
    controller: BinPickingController,
    *,
    start: Sequence[float],
    target: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
    dt: float = 1 / 30,
    duration: float = 20.0,
    latency: float = 0.1,
    noise: dict[str, float] | None = None,
    disturbance: Sequence[float] | Callable[[float], Sequence[float]] | None = None,
    seed: int | None = None,
) -> Trajectory:
    """Close the loop around the bin-picking controller (Eq. 4.14) on a 4-DOF kinematic arm.

    Parameters
    ----------
    start, target : (x, y, z, theta) in the arm frame, metres and radians.
    dt : control / camera period, s.
    latency : measurement delay, s (rounded to whole periods).
    noise : standard deviations ``{"xy", "z", "theta"}`` (default none); see :data:`RGBD_NOISE`.
    disturbance : velocity added to the plant each step, (4,) or a function of time.
    """
    _check_times(dt, duration, latency, "simulate_arm")
    rng = np.random.default_rng(seed)
    nz = noise or {}
    sd = np.array([nz.get("xy", 0.0), nz.get("xy", 0.0), nz.get("z", 0.0), nz.get("theta", 0.0)])
    x = np.asarray(start, np.float64).copy()
    tgt = np.asarray(target, np.float64)
    lag = int(round(latency / dt))
    hist: deque = deque([x.copy()] * (lag + 1), maxlen=lag + 1)
    steps = int(round(duration / dt))
    T, S, U, M, V, E = [], [], [], [], [], []
    for k in range(steps):
        t = k * dt
        seen = hist[0]
        e = _ARM_SIGN * (tgt - seen)
        e[3] = _wrap(e[3])
        e = e + rng.normal(0.0, 1.0, 4) * sd
        cmd = controller.command(*e)
        u = cmd.as_array()
        x = x + dt * (u + _disturb(disturbance, t, 4))
        hist.append(x.copy())
        T.append(t)
        S.append(x.copy())
        U.append(u)
        M.append(e)
        V.append(cmd.speed)
        E.append(cmd.kinetic_energy)
    return Trajectory(np.array(T), np.array(S), np.array(U), np.array(M), np.array(V), np.array(E), tgt)


def simulate_base(
    controller: DisinfectionBaseController,
    *,
    start: Sequence[float],
    standoff: float = 0.5,
    target_width: float = 0.2,
    dt: float = 1 / 30,
    duration: float = 20.0,
    latency: float = 0.1,
    noise: dict[str, float] | None = None,
    disturbance: Sequence[float] | Callable[[float], Sequence[float]] | None = None,
    seed: int | None = None,
) -> Trajectory:
    """Close the loop around the disinfection base controller (Eq. 4.24).

    State ``(x, d, phi)``: lateral offset of the base from the target's axis (m), distance to the
    target (m) and heading error (rad). Measurements: ``ex = -x``, ``ey = d - standoff``, and the
    edge errors ``ey1,2 = ey ± (target_width / 2) tan(phi)`` (the δH proxy of section 4.1.17).
    Commands move the base: ``x += vx dt``, ``d -= vy dt``, ``phi -= wz dt``. The target state is
    ``(0, standoff, 0)``. ``noise`` keys: ``"x"``, ``"depth"`` (per depth reading), metres.
    """
    _check_times(dt, duration, latency, "simulate_base")
    rng = np.random.default_rng(seed)
    nz = noise or {}
    s = np.asarray(start, np.float64).copy()
    lag = int(round(latency / dt))
    hist: deque = deque([s.copy()] * (lag + 1), maxlen=lag + 1)
    steps = int(round(duration / dt))
    T, S, U, M, V, E = [], [], [], [], [], []
    half = target_width / 2
    for k in range(steps):
        t = k * dt
        x, d, phi = hist[0]
        ex = -x + rng.normal(0.0, nz.get("x", 0.0))
        ey = d - standoff
        ey1 = ey + half * math.tan(phi) + rng.normal(0.0, nz.get("depth", 0.0))
        ey2 = ey - half * math.tan(phi) + rng.normal(0.0, nz.get("depth", 0.0))
        ey_m = 0.5 * (ey1 + ey2)
        cmd = controller.command(ex, ey_m, ey1, ey2)
        u = cmd.as_array()
        dist = _disturb(disturbance, t, 3)
        s = s + dt * np.array([u[0], -u[1], -u[2]]) + dt * dist
        hist.append(s.copy())
        T.append(t)
        S.append(s.copy())
        U.append(u)
        M.append((ex, ey_m, ey1, ey2))
        V.append(cmd.speed)
        E.append(cmd.kinetic_energy)
    tgt = np.array([0.0, standoff, 0.0])
    return Trajectory(np.array(T), np.array(S), np.array(U), np.array(M), np.array(V), np.array(E), tgt)
