"""The simulated picking cell on the console's Run page (``vaplan serve --cell``).

The Run page executes the bin-picking task (thesis Ch. 6, ``vaplan/examples/bin_picking_<condition>.yaml``)
through the executive on the MuJoCo cell: the autonomous modules are
:class:`vaplan.sim.cell.CellModules`' perception and sliding-mode control; the manual modules are
answered by a live human in one :class:`vaplan.sim.cell.teleop.TeleopCell` session -- the keyboard /
gamepad widget with the HUD (Figs. 2.5, 2.7, 4.16), mounted under :data:`CELL_PREFIX` behind the
console's own access rules (the token guard wraps every route of the app). The provider says so with
``answers_manual = True`` (:func:`vaplan.web.run.answers_manual`), so the console does not prompt; it
shows the widget in ``#teleop-slot`` while a manual cell module is up (``state.teleop``).
"""

from __future__ import annotations

import os
from typing import Any

from vaplan.errors import InputError

__all__ = ["CELL_PREFIX", "CONDITIONS", "LiveCellModules", "cell_task", "cell_setup"]

#: Where the teleop router is mounted.
CELL_PREFIX = "/cell"
CONDITIONS = ("uncluttered", "cluttered")


class LiveCellModules:
    """Module provider: the cell's autonomous modules, manual modes done in the live teleop session.

    Parameters
    ----------
    session : TeleopCell
        The live operator's session (shared by every browser tab).
    condition : "uncluttered" | "cluttered"
    seed : int
        Layout seed of :class:`~vaplan.sim.cell.CellModules`.
    live_timeout : float
        Seconds a manual subtask may wait for the operator (then a hard fault).
    """

    #: The console must not prompt for manual modes: the teleop session answers them.
    answers_manual = True
    #: Manual modes take the human's wall time; the console does not pace them.
    live_manual = True
    #: Where the widget is served (the Run page embeds it while a manual module is up).
    teleop_url = CELL_PREFIX + "/"

    def __init__(self, session: Any, *, condition: str = "uncluttered", seed: int = 0,
                 live_timeout: float | None = 600.0) -> None:
        from vaplan.sim.cell import CellModules

        self.session = session
        self.inner = CellModules(condition, seed=seed, live=session, live_timeout=live_timeout)

    def module_for(self, node: str, mode: str):
        return self.inner.module_for(node, mode)

    def cancel(self) -> None:
        """Stop: end a manual subtask the operator is still performing (a fault)."""
        self.session.cancel("stopped by operator")


def cell_task(condition: str):
    """The bundled fitted bin-picking task of ``condition`` (Table 6.2 values)."""
    from importlib import resources

    from vaplan.model import load_task

    if condition not in CONDITIONS:
        raise InputError(f"must be one of {', '.join(CONDITIONS)}, got {condition!r}", place="--cell")
    path = resources.files("vaplan") / "examples" / f"bin_picking_{condition}.yaml"
    return load_task(str(path))


def cell_setup(condition: str, *, seed: int = 0, live_timeout: float | None = 600.0,
               n_clutter: int | None = None) -> dict[str, Any]:
    """What :func:`vaplan.web.create_app` needs for ``--cell``: the task, a modules factory, the
    teleop router (mounted at :data:`CELL_PREFIX`) and the session."""
    from vaplan.errors import require

    task = cell_task(condition)
    os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo's first import (as vaplan.sim.cell does)
    require("mujoco", "sim")
    from vaplan.sim.cell.teleop import TeleopCell, router

    session = TeleopCell(condition, seed=seed, n_clutter=n_clutter)

    def factory(_task):
        return LiveCellModules(session, condition=condition, seed=seed, live_timeout=live_timeout)

    return {"task": task, "modules_factory": factory, "router": router(session), "session": session}
