"""Simulated operators of the disinfection cell: the average set (section 5.3) and the low performer
(Table 5.3).

The operator model is the picking cell's (:class:`vaplan.sim.cell.operators.OperatorModel`:
perception noise, reaction latency, joystick aggressiveness and noise, tolerances, decision time,
learning), read here as: ``px_noise`` for every image position they judge (the handle, the
nozzle, a marker), ``angle_noise`` for shapes and orientations, ``height_noise`` (relative) for
every distance readout of the HUD, ``tolerance_px`` / ``tolerance_height`` for when they stop.
What an operator decides from is only the HUD (the RGB frame and its readouts).
"""

from __future__ import annotations

import math
import random
from dataclasses import replace

from vaplan.errors import InputError
from vaplan.sim.cell.operators import OperatorModel

__all__ = ["OPERATOR_SETS", "make_disinfection_operators", "low_performer", "OperatorModel"]

OPERATOR_SETS = ("average", "low")


def make_disinfection_operators(m: int, *, seed: int = 0, operator_set: str = "average") -> list[OperatorModel]:
    """``m`` operators ``op1..opm``: skills drawn from a fixed seed (``average``), or ``m`` copies
    (learning apart, with their own draws) of the low performer (``low``)."""
    if operator_set not in OPERATOR_SETS:
        raise InputError(f"unknown operator set {operator_set!r}; expected average or low", place="--operator-set")
    rng = random.Random(f"door-operators-{seed}")
    out = []
    for i in range(m):
        u = rng.uniform
        op = OperatorModel(
            f"op{i + 1}", px_noise=u(2.0, 5.0), angle_noise=math.radians(u(4.0, 10.0)),
            height_noise=u(0.04, 0.10), latency=u(0.25, 0.45), aggressiveness=u(0.7, 1.3),
            hand_noise=u(0.08, 0.18), tolerance_px=u(3.0, 6.0), tolerance_angle=math.radians(u(1.5, 3.0)),
            tolerance_height=u(0.015, 0.03), think=u(1.5, 3.0), novice=u(1.3, 1.9), learning_rate=u(0.3, 0.9))
        out.append(low_performer(op) if operator_set == "low" else op)
    return out


def low_performer(op: OperatorModel) -> OperatorModel:
    """The Table 5.3 operator, read as error rates (``examples/disinfection_low_performer.yaml``):
    they fail more often at every manual module and are slower at most. Modelled as slower to
    decide and react (x2.5 think time, x1.7 latency), noisier eyes and hands, and sloppier: they
    stop at twice the average operator's tolerances and re-attempt only a gross error (``recheck``
    x1.5), so more of what they hand on is off and the judge sees it."""
    return replace(op, px_noise=op.px_noise * 1.6, angle_noise=op.angle_noise * 1.5, height_noise=op.height_noise * 1.5,
                   latency=op.latency * 1.7, hand_noise=op.hand_noise * 1.8, think=op.think * 2.5,
                   aggressiveness=op.aggressiveness * 0.7, novice=max(op.novice, 1.8),
                   tolerance_px=op.tolerance_px * 2.0, tolerance_height=op.tolerance_height * 2.0,
                   tolerance_angle=op.tolerance_angle * 2.0, recheck=op.recheck * 1.5)
