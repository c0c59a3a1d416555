"""The simulated disinfection cell of thesis Ch. 5: a mobile manipulator sprays a door handle.

MuJoCo world (:mod:`~vaplan.sim.disinfection.world`), perception
(:mod:`~vaplan.sim.disinfection.perception`), the conic-prism coverage trajectory and dose map
(:mod:`~vaplan.sim.disinfection.coverage`), P1-P7 as executive modules, autonomous and manual
(:mod:`~vaplan.sim.disinfection.modules`), simulated operators
(:mod:`~vaplan.sim.disinfection.operators`). See docs/disinfection_cell.md.
"""

from __future__ import annotations

import os
from importlib import resources

os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo picks its GL backend when first imported

__all__ = ["skeleton", "DoorCell", "DoorScene", "generate_door_scene", "DoorModules", "HANDLE_TYPES"]


def skeleton():
    """The shipped ``vaplan/1`` task graph of the cell (disinfection_skeleton.yaml)."""
    import vaplan

    text = resources.files(__package__).joinpath("disinfection_skeleton.yaml").read_text()
    return vaplan.loads_task(text, source="disinfection_skeleton.yaml")


def __getattr__(name):
    if name in ("DoorCell", "DoorScene", "generate_door_scene", "HANDLE_TYPES"):
        from vaplan.sim.disinfection import world

        return getattr(world, name)
    if name == "DoorModules":
        from vaplan.sim.disinfection.modules import DoorModules

        return DoorModules
    raise AttributeError(name)
