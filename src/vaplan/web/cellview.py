"""A simulated cell on the console's Run page (``vaplan serve --cell``).

``--cell uncluttered|cluttered``: the bin-picking task (thesis Ch. 6,
``vaplan/examples/bin_picking_<condition>.yaml``) on the MuJoCo picking cell, the autonomous modules
:class:`vaplan.sim.picking.CellModules`' perception and sliding-mode control, the manual ones done by a
live human in one :class:`vaplan.sim.picking.pick_teleop.TeleopCell` session. ``--cell disinfection``: the
disinfection task (thesis Ch. 5, ``vaplan/examples/disinfection.yaml``, Table 5.1 values) on the
MuJoCo door cell, the autonomous modules :class:`vaplan.sim.disinfection.DoorModules`' own, the
manual ones done in one :class:`vaplan.sim.disinfection.door_teleop.TeleopDoor` session.

Either session is served by the same router and widget (:mod:`vaplan.web.routers.teleop`: the HUD
and the subtask's controls), mounted under :data:`CELL_PREFIX` behind the console's own access rules
(the token guard wraps every route of the app). The provider says so with ``answers_manual = True``
(:func:`vaplan.web.paced_modules.answers_manual`), so the console does not prompt; it shows the widget in
``#teleop-slot`` while a manual cell module is up (``state.teleop``).
"""

from __future__ import annotations

from typing import Any

__all__ = ["CELL_PREFIX", "LiveCellModules", "cell_task", "cell_setup"]

#: Where the teleop router is mounted.
CELL_PREFIX = "/cell"


class LiveCellModules:
    """Module provider: a cell's autonomous modules, its manual modes done in the live teleop session.

    Parameters
    ----------
    session : TeleopCell or TeleopDoor
        The live operator's session (shared by every browser tab).
    condition : str
        One of :data:`vaplan.sim.CELLS`.
    seed : int
        Layout seed of the cell's modules.
    live_timeout : float
        Seconds a manual subtask may wait for the operator (then a fault).
    """

    #: The console must not prompt for manual modes: the teleop session answers them.
    answers_manual = True
    #: Manual modes take the human's wall time; the console does not pace them.
    live_manual = True
    #: Where the widget is served (the Run page embeds it while a manual module is up).
    teleop_url = CELL_PREFIX + "/"

    def __init__(self, session: Any, *, condition: str = "uncluttered", seed: int = 0,
                 live_timeout: float | None = 600.0) -> None:
        self.session = session
        session.clear_cancel()  # a stop of an earlier run ends none of this run's subtasks
        from vaplan.sim.cells import cell_entry

        self.inner = cell_entry(condition).live_modules(session, seed=seed, live_timeout=live_timeout)

    @property
    def provides_recovery(self) -> bool:
        """Whether the cell's modules have recovery modules (the door cell's reset and back-off)."""
        return bool(getattr(self.inner, "provides_recovery", False))

    def module_for(self, node: str, mode: str):
        return self.inner.module_for(node, mode)

    def cancel(self) -> None:
        """Stop: end a manual subtask the operator is still performing (a fault)."""
        self.session.cancel("stopped by operator")


def cell_task(condition: str):
    """The bundled task of ``condition`` (:data:`vaplan.sim.CELLS`): the fitted bin-picking task
    (Table 6.2 values) or the disinfection task (Table 5.1 values)."""
    from vaplan.sim.cells import cell_entry

    return cell_entry(condition).task()


def cell_setup(condition: str, *, seed: int = 0, live_timeout: float | None = 600.0,
               n_clutter: int | None = None, scene: Any = None, paused: Any = None) -> dict[str, Any]:
    """What :func:`vaplan.web.create_app` needs for ``--cell``: the task, a modules factory, the
    teleop router (mounted at :data:`CELL_PREFIX`) and the session. ``paused`` (a callable, true
    while the run is held) stops the session's clock; ``n_clutter`` (picking) and ``scene`` (the
    door cell's stand-alone layout) are for tests."""
    from vaplan.errors import require
    from vaplan.sim.cells import cell_entry  # importing vaplan.sim sets MUJOCO_GL

    entry = cell_entry(condition)
    task = entry.task()
    require("mujoco", "sim")
    from vaplan.web.routers.teleop import router

    options = {k: v for k, v in (("n_clutter", n_clutter), ("scene", scene)) if v is not None}
    session: Any = entry.session(seed=seed, **options)

    def factory(_task):
        return LiveCellModules(session, condition=condition, seed=seed, live_timeout=live_timeout)

    return {"task": task, "modules_factory": factory, "router": router(session, paused=paused), "session": session}
