"""What one trial of the picking cell carries between its modules."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vaplan.sim.provider import TrialState as _TrialState

__all__ = ["Estimate", "TrialState"]


@dataclass
class Estimate:
    """The robot's estimate of the tracked target, in world coordinates."""

    name: str | None
    xy: np.ndarray
    top: float  # world z of the target's top surface
    table: float  # world z of the work surface
    angle: float | None  # world angle of the closing direction (None: round)
    misses: int = 0


@dataclass
class TrialState(_TrialState):
    """What persists between the modules of one trial (``cell``: its
    :class:`~vaplan.sim.picking.pick_world.Cell`).

    ``wanted`` is the specified item (the index of one of the four targets, which the operator asked
    for; ``None``: any of the four will do); ``target`` is the object being picked as the *judge* knows it (a ground-truth index, set by
    the outcome detector from what the robot or the operator selected); ``estimate`` is the
    robot's track; ``operator`` the simulated operator's memory of their target (what it looks
    like and where they last saw it, :class:`vaplan.sim.picking.pick_operators.Sight`); ``clock0`` the
    trial's simulated time when this cell was laid out (the cells before it, restarts included), so
    ``clock0 + cell.time`` is the trial's simulated clock."""

    wanted: int | None = None
    target: int | None = None
    estimate: Estimate | None = None
    operator: object | None = None
    lifted: bool = False
    clock0: float = 0.0
    log: list = field(default_factory=list)
