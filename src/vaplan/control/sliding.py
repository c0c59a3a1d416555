"""Sliding-mode controllers built from regional proportional gains (Eq. 4.10-4.25).

Reading of the thesis (documented choices where the printed equations are ambiguous):

* **Units.** Switching thresholds are in cm / degrees as printed. The linear gains multiply the
  error *in centimetres* and the result is a fraction of ``V_LIM``: ``v = V_LIM * sigma * e_cm``,
  saturated at ``V_LIM``. With ``sigma = 0.05`` that is a 2 /s proportional gain (0.5 s time
  constant) near the target, 0.4 /s far away, which is the only scale on which the printed
  numbers give a usable controller.
* **Eq. 4.14's term order** ``V_LIM [σX ex, σY ey, σZ, σθ ez, eθ]`` is read as Eq. 4.25 prints it:
  ``[σX ex, σY ey, σZ ez, σθ eθ]``.
* **Eq. 4.13 (angular).** ``σθ`` is 10 deg/s (``|eθ| > 15 deg``) or 5 deg/s (``|eθ| <= 15 deg``): a
  switching angular rate ``θ̇ = σθ sat(eθ / φ)`` with a boundary layer ``φ`` (2 deg, ours) inside
  which it is proportional, so it does not chatter.
* **Eq. 4.11's negative sign** is the camera's y axis pointing against the arm's y axis
  (Fig. 4.15): the error is measured in the camera frame and the command is in the arm frame.
* **Eq. 4.10** has no gain inside 5 cm: the x axis has a ±5 cm dead band (``x_near_gain`` = 0).
  Set ``x_near_gain`` (e.g. 0.05) for a tighter final approach.
* **Eq. 4.24 (base rotation)** prints ``σθ |e_y1 - e_y2|``, which can only turn one way; the
  signed ``σθ (e_y1 - e_y2)`` is used.
* **Safety.** The commanded linear velocity vector is scaled so its norm never exceeds
  ``V_LIM`` (per-axis saturation alone would allow ``sqrt(3) V_LIM``), and every command carries
  its kinetic energy ``1/2 m |v|^2``, which must stay under the 1 J injury threshold; the
  constructor refuses a ``moving_mass`` for which ``1/2 m V_LIM^2 >= 1 J``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan._checks import check_number
from vaplan.errors import InputError

__all__ = [
    "V_LIM",
    "INJURY_THRESHOLD_J",
    "kinetic_energy",
    "check_kinetic_energy",
    "ArmCommand",
    "BaseCommand",
    "BinPickingController",
    "DisinfectionArmController",
    "DisinfectionBaseController",
]

#: Peak linear speed, m/s (40 cm/s, section 4.1.16).
V_LIM: float = 0.40
#: Kinetic-energy injury threshold, joules (section 4.1.16, ref. [37]).
INJURY_THRESHOLD_J: float = 1.0

_CM = 100.0


def kinetic_energy(velocity, mass: float) -> float:
    """Kinetic energy ``1/2 m |v|^2`` of a moving mass.

    Parameters
    ----------
    velocity : array_like
        A linear velocity vector (m/s).
    mass : float
        The mass (kg).

    Returns
    -------
    float
        The energy in joules.

    Examples
    --------
    >>> from vaplan.control.sliding import kinetic_energy
    >>> kinetic_energy([0.3, 0.4], 2.0)
    0.25
    """
    v = np.asarray(velocity, np.float64)
    return 0.5 * float(mass) * float(v @ v)


def check_kinetic_energy(mass: float, v_lim: float = V_LIM, limit: float = INJURY_THRESHOLD_J) -> float:
    """Energy at ``v_lim`` for ``mass``, checked against ``limit``.

    With ``V_LIM = 0.40`` m/s the moving robot/object mass must stay under 12.5 kg.

    Parameters
    ----------
    mass : float
        The moving mass (kg).
    v_lim : float, default 0.4
        The speed limit (m/s).
    limit : float, default 1.0
        The energy the motion must stay below (J).

    Returns
    -------
    float
        The energy at ``v_lim`` in joules.

    Raises
    ------
    vaplan.errors.InputError
        When the energy is not below ``limit``.
    """
    check_number(mass, "mass", low=0, low_open=True, place="moving_mass")
    check_number(v_lim, "v_lim", low=0, low_open=True, place="moving_mass")
    e = 0.5 * mass * v_lim * v_lim
    if e >= limit:
        raise InputError(
            f"kinetic energy at V_LIM = {v_lim} m/s with {mass} kg is {e:.3f} J, not below the "
            f"{limit} J injury threshold",
            place="moving_mass",
        )
    return e


def _limit_norm(v: np.ndarray, v_lim: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= v_lim else v * (v_lim / n)


def _sat(x: float) -> float:
    return max(-1.0, min(1.0, x))


@dataclass(frozen=True)
class ArmCommand:
    """Arm velocity command: linear (m/s, arm frame), roll rate (rad/s), and its kinetic energy."""

    vx: float
    vy: float
    vz: float
    wz: float
    kinetic_energy: float

    @property
    def speed(self) -> float:
        return math.sqrt(self.vx**2 + self.vy**2 + self.vz**2)

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.vz, self.wz])


@dataclass(frozen=True)
class BaseCommand:
    """Base velocity command: lateral ``vx``, forward ``vy`` (m/s), yaw rate ``wz`` (rad/s)."""

    vx: float
    vy: float
    wz: float
    kinetic_energy: float

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.wz])


@dataclass(frozen=True, kw_only=True)
class BinPickingController:
    """The 4-DOF bin-picking arm controller, Eq. 4.10-4.14.

    Switching functions (thesis values as defaults; thresholds in metres / radians here):

    - Eq. 4.10 ``σX = 0.05 (|ex| > 5 cm)`` (``x_near_gain`` = 0 inside),
    - Eq. 4.11 ``σY = -0.01 (|ey| > 25 cm) - 0.05 (|ey| <= 25 cm)``,
    - Eq. 4.12 ``σZ = 0.01 (|ez| > 25 cm) + 0.05 (|ez| <= 25 cm)``,
    - Eq. 4.13 ``σθ = 10 deg (|eθ| > 15 deg) + 5 deg (|eθ| <= 15 deg)`` (rates, deg/s),
    - Eq. 4.14 ``<ẋ, ẏ, ż, θ̇> = V_LIM [σX ex, σY ey, σZ ez, σθ eθ]`` (see module notes).

    Errors are target minus current, measured in the camera frame (x, y in the image plane, z
    along the optical axis = measured plane distance minus the desired stand-off, θ the grasp
    angle minus the gripper roll), in metres and radians.
    """

    v_lim: float = V_LIM
    moving_mass: float = 5.0
    x_threshold: float = 0.05
    x_far_gain: float = 0.05
    x_near_gain: float = 0.0
    y_threshold: float = 0.25
    y_far_gain: float = -0.01
    y_near_gain: float = -0.05
    z_threshold: float = 0.25
    z_far_gain: float = 0.01
    z_near_gain: float = 0.05
    theta_threshold: float = math.radians(15.0)
    theta_far_rate: float = math.radians(10.0)
    theta_near_rate: float = math.radians(5.0)
    theta_band: float = math.radians(2.0)

    def __post_init__(self):
        check_kinetic_energy(self.moving_mass, self.v_lim)

    # switching functions ------------------------------------------------------------------
    def sigma_x(self, ex: float) -> float:
        """Eq. 4.10."""
        return self.x_far_gain if abs(ex) > self.x_threshold else self.x_near_gain

    def sigma_y(self, ey: float) -> float:
        """Eq. 4.11."""
        return self.y_far_gain if abs(ey) > self.y_threshold else self.y_near_gain

    def sigma_z(self, ez: float) -> float:
        """Eq. 4.12."""
        return self.z_far_gain if abs(ez) > self.z_threshold else self.z_near_gain

    def sigma_theta(self, eth: float) -> float:
        """Eq. 4.13 (rad/s)."""
        return self.theta_far_rate if abs(eth) > self.theta_threshold else self.theta_near_rate

    def command(self, ex: float, ey: float, ez: float, etheta: float) -> ArmCommand:
        """Eq. 4.14: the arm velocity for camera-frame errors (m, m, m, rad)."""
        if not (math.isfinite(ex) and math.isfinite(ey) and math.isfinite(ez) and math.isfinite(etheta)):
            for name, v in (("ex", ex), ("ey", ey), ("ez", ez), ("etheta", etheta)):
                check_number(v, name, place=f"{type(self).__name__}.command")
        lin = np.array(
            [
                _sat(self.sigma_x(ex) * ex * _CM),
                _sat(self.sigma_y(ey) * ey * _CM),
                _sat(self.sigma_z(ez) * ez * _CM),
            ]
        ) * self.v_lim
        lin = _limit_norm(lin, self.v_lim)
        wz = self.sigma_theta(etheta) * _sat(etheta / self.theta_band)
        ke = kinetic_energy(lin, self.moving_mass)
        if ke >= INJURY_THRESHOLD_J:  # pragma: no cover - guaranteed by __post_init__ and the norm limit
            raise AssertionError(f"kinetic energy {ke} J over the injury threshold")
        return ArmCommand(float(lin[0]), float(lin[1]), float(lin[2]), float(wz), ke)


@dataclass(frozen=True, kw_only=True)
class DisinfectionArmController(BinPickingController):
    """The disinfection arm controller, Eq. 4.20-4.23 and 4.25 (same switching functions)."""


@dataclass(frozen=True, kw_only=True)
class DisinfectionBaseController:
    """The disinfection base controller, Eq. 4.15-4.19 and 4.24.

    - Eq. 4.15-4.17 ``σx = [0.5 (ey > 60 cm) + 0.15 (ey <= 60 cm)] · [0.015 (|ex| > 30 cm) +
      0.01 (|ex| <= 30 cm)] · (|ey| > 25 cm) · V_LIM``,
    - Eq. 4.18 ``σy = 0.25 (|ey| > 5 cm) · V_LIM``,
    - Eq. 4.19 ``σθ = 0.15 V_LIM (ey1 < 25 cm)(ey2 < 25 cm)``,
    - Eq. 4.24 ``[ẋ, ẏ, θ̇] = [σx ex, σy ey, σθ (ey1 - ey2)]`` (signed; see module notes).

    ``ex`` is the lateral offset of the target, ``ey`` the distance still to go to the stand-off
    (measured distance minus stand-off), ``ey1``/``ey2`` the same at the left/right edges of the
    target's bounding box (so ``ey1 - ey2`` is the δH proxy for the heading error). Errors in
    metres, multiplied in cm as for the arm; ``θ̇`` in rad/s per cm of δH times ``V_LIM``.
    """

    v_lim: float = V_LIM
    moving_mass: float = 5.0
    far_y: float = 0.60
    x_far_y_gain: float = 0.5
    x_near_y_gain: float = 0.15
    x_threshold: float = 0.30
    x_far_gain: float = 0.015
    x_near_gain: float = 0.01
    x_stop_y: float = 0.25
    y_deadband: float = 0.05
    y_gain: float = 0.25
    theta_gain: float = 0.15
    theta_zone: float = 0.25

    def __post_init__(self):
        check_kinetic_energy(self.moving_mass, self.v_lim)

    def sigma_x(self, ex: float, ey: float) -> float:
        """Eq. 4.15-4.17."""
        a = self.x_far_y_gain if ey > self.far_y else self.x_near_y_gain
        b = self.x_far_gain if abs(ex) > self.x_threshold else self.x_near_gain
        return a * b * (1.0 if abs(ey) > self.x_stop_y else 0.0) * self.v_lim

    def sigma_y(self, ex: float, ey: float) -> float:
        """Eq. 4.18."""
        return self.y_gain * (1.0 if abs(ey) > self.y_deadband else 0.0) * self.v_lim

    def sigma_theta(self, ey1: float, ey2: float) -> float:
        """Eq. 4.19."""
        return self.theta_gain * self.v_lim * float(ey1 < self.theta_zone and ey2 < self.theta_zone)

    def command(self, ex: float, ey: float, ey1: float, ey2: float) -> BaseCommand:
        """Eq. 4.24: base velocity for the measured errors (m)."""
        if not (math.isfinite(ex) and math.isfinite(ey) and math.isfinite(ey1) and math.isfinite(ey2)):
            for name, v in (("ex", ex), ("ey", ey), ("ey1", ey1), ("ey2", ey2)):
                check_number(v, name, place=f"{type(self).__name__}.command")
        lin = np.array(
            [
                max(-self.v_lim, min(self.v_lim, self.sigma_x(ex, ey) * ex * _CM)),
                max(-self.v_lim, min(self.v_lim, self.sigma_y(ex, ey) * ey * _CM)),
            ]
        )
        lin = _limit_norm(lin, self.v_lim)
        wz = self.sigma_theta(ey1, ey2) * (ey1 - ey2) * _CM
        return BaseCommand(float(lin[0]), float(lin[1]), float(wz), kinetic_energy(lin, self.moving_mass))
