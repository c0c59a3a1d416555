"""Sliding-mode visual-servo controllers of thesis sections 4.1.16-4.1.17 (Eq. 4.10-4.25).

- :class:`BinPickingController` — the 4-DOF arm controller (x, y, z, theta_z) of Eq. 4.10-4.14
  (the disinfection arm, Eq. 4.20-4.23 and 4.25, uses the same switching functions);
- :class:`DisinfectionBaseController` — the base controller of Eq. 4.15-4.19 and 4.24;
- :mod:`vaplan.control.plant` — a kinematic plant with measurement noise, latency and disturbances
  for closed-loop tests.

Units: errors in metres and radians at the API; the thesis' switching thresholds are in cm and
degrees and its gains multiply errors in cm (see each class). Velocities in m/s and rad/s.
"""

from __future__ import annotations

from vaplan.control.sliding import (
    INJURY_THRESHOLD_J,
    V_LIM,
    ArmCommand,
    BaseCommand,
    BinPickingController,
    DisinfectionArmController,
    DisinfectionBaseController,
    check_kinetic_energy,
    kinetic_energy,
)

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
