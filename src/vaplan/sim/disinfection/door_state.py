"""What one trial of the disinfection cell carries between its modules."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vaplan.sim.disinfection.door_world import DoorFrame
from vaplan.sim.provider import TrialState as _TrialState

__all__ = ["TrialState", "MODULE_TIMEOUT"]

#: A module that has not finished after this many simulated seconds has failed.
MODULE_TIMEOUT = 40.0


@dataclass
class TrialState(_TrialState):
    """What persists between the modules of one trial (the robot's beliefs and the judge's facts;
    ``cell``: its :class:`~vaplan.sim.disinfection.door_world.DoorCell`)."""

    target: np.ndarray | None = None  # the robot's estimate of the handle (world)
    centre: np.ndarray | None = None  # P4: grip centre (world)
    half: np.ndarray | None = None  # P4: half extents along world x, y, z
    model: str | None = None  # P5: the coverage model
    last: tuple[str, str] | None = None  # the (node, mode) executed last
    coverage: list[float] = field(default_factory=list)  # after each P7 execution
    hud: DoorFrame | None = None  # the HUD image the operator looked at last
    hud_pose: np.ndarray | None = None  # the robot's joint positions when it was rendered
    tracks: int = 0  # manual P3 attempts so far in this trial (the operator remembers a failure)
    stowed: bool = False  # the arm in its travel pose (a trial's start, after a reset)
