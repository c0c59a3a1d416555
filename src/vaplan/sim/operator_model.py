"""The simulated operator of the MuJoCo cells: a person's perception noise, reaction time, hands,
tolerances, decision time and learning, as numbers each cell reads for its own HUD.

Each cell decides what the numbers act on (the picking cell: the wrist-camera image and the
joystick's axis modes, :mod:`vaplan.sim.picking.pick_operators`; the disinfection cell: the mast
camera, the distance readouts and the overlays, :mod:`vaplan.sim.disinfection.door_operators`); the
model, its learning curve and its decision time are the same everywhere:

- ``px_noise`` (pixels), ``angle_noise`` (radians), ``height_noise`` (relative): the standard
  deviations of what they judge on the HUD; a misjudgement drifts from glance to glance with
  correlation :data:`PERSISTENCE`;
- ``latency``: what they do is based on a glance this old; ``glance``: seconds between looks;
- ``aggressiveness``: joystick deflection per unit of perceived error, ``hand_noise`` its noise;
- ``tolerance_*``: when they stop; ``recheck``: one more look after stopping re-attempts (a soft
  error) when the error looks larger than ``recheck`` x the tolerance;
- ``think``: the mean decision time before a subtask (:meth:`OperatorModel.decision_time`);
- learning across trials (Tables 6.1 -> 6.2): at the operator's ``t``-th trial every noise, the
  latency and the think time are multiplied by ``1 + (novice - 1) exp(-learning_rate (t - 1))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

__all__ = ["OperatorModel", "PERSISTENCE"]

#: Correlation of an operator's perception error from one glance to the next: a person misjudges a
#: position persistently for a while (about half a second at 0.1 s glances), not afresh each glance.
PERSISTENCE = 0.8


@dataclass(frozen=True)
class OperatorModel:
    """One simulated operator (the module docstring gives every parameter's meaning).

    Attributes
    ----------
    name : str
        The operator's id (``ctx.operator_id`` of their trials).
    """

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
    clearance: float = 0.015  # metres: the fingertips are kept at least this far above the table
    think: float = 1.2  # mean decision time, seconds
    novice: float = 1.6
    learning_rate: float = 0.6

    def factor(self, trial_index: int | None) -> float:
        """The learning multiplier at the operator's ``trial_index``-th trial.

        Parameters
        ----------
        trial_index : int or None
            The trial's 1-based index among the operator's trials (None: the first).

        Returns
        -------
        float
        """
        t = 1 if trial_index is None else max(1, int(trial_index))
        return 1.0 + (self.novice - 1.0) * math.exp(-self.learning_rate * (t - 1))

    def at_trial(self, trial_index: int | None) -> OperatorModel:
        """This operator's skill at that trial (noises, latency and think time scaled).

        Parameters
        ----------
        trial_index : int or None
            The trial's 1-based index among the operator's trials.

        Returns
        -------
        OperatorModel
        """
        f = self.factor(trial_index)
        return replace(self, px_noise=self.px_noise * f, angle_noise=self.angle_noise * f,
                       height_noise=self.height_noise * f, latency=self.latency * f,
                       hand_noise=self.hand_noise * f, think=self.think * f, novice=1.0)

    def decision_time(self, rng, *, spread: float) -> float:
        """Seconds spent deciding before acting: lognormal with mean :attr:`think` and log-spread
        ``spread``.

        Parameters
        ----------
        rng : numpy.random.Generator
            The draw's source.
        spread : float
            The standard deviation of the time's logarithm.

        Returns
        -------
        float
        """
        return float(self.think * rng.lognormal(-spread * spread / 2, spread))
