"""The simulated disinfection cell of thesis Ch. 5, one cell of :mod:`vaplan.sim`'s framework: a
mobile manipulator sprays a door handle.

The MuJoCo world (:mod:`~vaplan.sim.disinfection.door_world`), the robot's perception
(:mod:`~vaplan.sim.disinfection.door_perception`), the conic-prism coverage trajectory and dose map
(:mod:`~vaplan.sim.disinfection.coverage`), P1-P7 as executive modules
(:mod:`~vaplan.sim.disinfection.door_modules`: autonomous
:mod:`~vaplan.sim.disinfection.door_autonomous`, manual :mod:`~vaplan.sim.disinfection.door_manual`,
their motions :mod:`~vaplan.sim.disinfection.door_motion`), the judge
(:mod:`~vaplan.sim.disinfection.door_judge`), the simulated operators and their perception of the
HUD (:mod:`~vaplan.sim.disinfection.door_operators`), live teleoperation
(:mod:`~vaplan.sim.disinfection.door_teleop`) and the experiment
(:mod:`~vaplan.sim.disinfection.door_experiment`). With several modes and scenes
(``skeleton(modes=True)``): the assisted P6 (:mod:`~vaplan.sim.disinfection.door_assisted`), the
glare classifier (:mod:`~vaplan.sim.disinfection.door_scene`) and the contexts experiment
(:mod:`~vaplan.sim.disinfection.door_contexts`). See docs/disinfection_cell.md.
"""

from __future__ import annotations

from importlib import resources

__all__ = ["skeleton", "DoorCell", "DoorScene", "generate_door_scene", "DoorModules", "HANDLE_TYPES",
           "teleop_session", "live_modules"]


def skeleton(*, modes: bool = False):
    """The shipped ``vaplan/1`` task graph of the cell: disinfection_skeleton.yaml (the thesis'
    ``autonomous`` and ``manual``), or with ``modes`` disinfection_modes.yaml, the same graph with
    the modes ``manual``, ``assisted`` (P6), ``autonomous`` and ``autonomous_cascade`` (P1) and the
    contexts ``clear`` and ``glare`` (docs/disinfection_cell.md, "Several modes and scenes")."""
    import vaplan

    name = "disinfection_modes.yaml" if modes else "disinfection_skeleton.yaml"
    text = resources.files(__package__).joinpath(name).read_text()
    return vaplan.loads_task(text, source=name)


def teleop_session(*, seed: int = 0, scene=None):
    """A live teleop session on the door cell (:data:`vaplan.sim.CELLS`)."""
    from vaplan.sim.disinfection.door_teleop import TeleopDoor

    return TeleopDoor(seed=seed, scene=scene)


def live_modules(session, *, seed: int = 0, live_timeout: float | None = 600.0):
    """The cell's modules with the manual ones done by the person in ``session`` (:data:`vaplan.sim.CELLS`):
    each trial has its random layout with the robot starting turned to the handle, so the person's
    first camera view is the door."""
    from vaplan.sim.disinfection.door_modules import DoorModules
    from vaplan.sim.disinfection.door_world import facing_handle, generate_door_scene

    modules = DoorModules(seed=seed, live=session, live_timeout=live_timeout)
    modules.scenes = lambda trial_id: facing_handle(generate_door_scene(seed=modules.layout_seed(trial_id)))
    return modules


def __getattr__(name):
    if name in ("DoorCell", "DoorScene", "generate_door_scene", "HANDLE_TYPES"):
        from vaplan.sim.disinfection import door_world

        return getattr(door_world, name)
    if name == "DoorModules":
        from vaplan.sim.disinfection.door_modules import DoorModules

        return DoorModules
    raise AttributeError(name)
