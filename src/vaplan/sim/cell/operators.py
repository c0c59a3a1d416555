"""Simulated human operators for the picking cell: joystick axis commands, noisy perception, learning.

Perception model ("human perception of the camera image"). The operator sees only what the HUD
shows (section 4.1.18, Fig. 4.16): the wrist-camera image, the yaw line and the centre distance
readout. We do not simulate a visual cortex; instead, at every *glance* (each ``glance`` seconds)
the operator's estimate of a quantity is what the image shows plus per-person Gaussian noise:

- the target's image position: its projection into the wrist camera (pinhole) + ``N(0, px_noise)``
  pixels, available only while that point is inside the image (out of view: no estimate);
- the angle between the target's long side and the yaw line: the visible grasp angle +
  ``N(0, angle_noise)`` (round objects: any angle is fine, the operator does not rotate);
- the height still to go: the HUD's centre distance minus the operator's guess of the object's
  height, with relative noise ``height_noise``.

Acting model. The operator pushes the joystick proportionally to the perceived error
(``aggressiveness`` = deflection per unit error, saturated at full deflection), with deflection
noise ``hand_noise``; what they do is based on a glance ``latency`` seconds old (reaction time),
so a fast operator overshoots and corrects. Full deflection is :data:`JOY_SPEED` (linear) or
:data:`JOY_ROLL` (roll). The operator stops when the perceived error is within ``tolerance``
(pixels / degrees / mm), then takes one more look: if the error looks larger than
``recheck`` x the tolerance they re-attempt (a *soft error*, section 6.2: the module returns
``Retry``). Before each subtask they spend a decision time (lognormal, mean ``think``).

Learning across trials (Tables 6.1 -> 6.2): at the operator's ``t``-th trial every noise, the
latency and the think time are multiplied by ``1 + (f0 - 1) exp(-rate (t - 1))`` (``f0`` =
``novice``, ``rate`` = ``learning_rate``).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

__all__ = ["OperatorModel", "make_cell_operators", "JOY_SPEED", "JOY_ROLL"]

#: Linear speed at full joystick deflection, m/s.
JOY_SPEED = 0.10
#: Roll rate at full deflection, rad/s (30 deg/s).
JOY_ROLL = math.radians(30.0)


@dataclass(frozen=True)
class OperatorModel:
    """One simulated operator (see the module docstring for every parameter's meaning)."""

    name: str
    px_noise: float = 3.0  # pixels at 320x240
    angle_noise: float = math.radians(6.0)
    height_noise: float = 0.15  # relative
    latency: float = 0.3  # seconds
    glance: float = 0.1  # seconds between looks
    aggressiveness: float = 1.0
    hand_noise: float = 0.1  # deflection std
    tolerance_px: float = 4.0
    tolerance_angle: float = math.radians(6.0)
    tolerance_height: float = 0.004  # metres
    recheck: float = 2.0
    think: float = 1.2  # mean decision time, seconds
    novice: float = 1.6
    learning_rate: float = 0.6

    def factor(self, trial_index: int | None) -> float:
        """The learning multiplier at the operator's ``trial_index``-th trial (1-based)."""
        t = 1 if trial_index is None else max(1, int(trial_index))
        return 1.0 + (self.novice - 1.0) * math.exp(-self.learning_rate * (t - 1))

    def at_trial(self, trial_index: int | None) -> OperatorModel:
        """This operator's skill at that trial (noises, latency and think time scaled)."""
        f = self.factor(trial_index)
        return replace(self, px_noise=self.px_noise * f, angle_noise=self.angle_noise * f,
                       height_noise=self.height_noise * f, latency=self.latency * f,
                       hand_noise=self.hand_noise * f, think=self.think * f, novice=1.0)


def make_cell_operators(m: int, *, seed: int = 0) -> list[OperatorModel]:
    """``m`` operators ``op1..opm`` with skills drawn from a fixed seed (uniform ranges: pixel noise
    2-5 px, angle noise 4-9 deg, height noise 10-25 %, latency 0.2-0.45 s, aggressiveness 0.7-1.4,
    tolerances 3-6 px / 4-8 deg / 3-6 mm, think time 0.8-1.8 s, novice factor 1.3-2.0, learning
    rate 0.3-1.0)."""
    rng = random.Random(f"cell-operators-{seed}")
    out = []
    for i in range(m):
        u = rng.uniform
        out.append(OperatorModel(
            f"op{i + 1}", px_noise=u(2.0, 5.0), angle_noise=math.radians(u(4.0, 9.0)),
            height_noise=u(0.10, 0.25), latency=u(0.2, 0.45), aggressiveness=u(0.7, 1.4),
            tolerance_px=u(3.0, 6.0), tolerance_angle=math.radians(u(4.0, 8.0)),
            tolerance_height=u(0.003, 0.006), think=u(0.8, 1.8), novice=u(1.3, 2.0),
            learning_rate=u(0.3, 1.0)))
    return out
