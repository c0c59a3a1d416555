"""The simulated picking cell of thesis Ch. 6, one cell of :mod:`vaplan.sim`'s framework: the MuJoCo
world (:mod:`~vaplan.sim.picking.pick_world`), P1-P5 as modules (:mod:`~vaplan.sim.picking.pick_modules`,
autonomous :mod:`~vaplan.sim.picking.pick_autonomous`, manual :mod:`~vaplan.sim.picking.pick_manual`),
the outcome detector (:mod:`~vaplan.sim.picking.pick_judge`), the operators' perception of the HUD
(:mod:`~vaplan.sim.picking.pick_operators`), live teleoperation
(:mod:`~vaplan.sim.picking.pick_teleop`) and the end-to-end experiment
(:mod:`~vaplan.sim.picking.pick_experiment`).

See docs/picking_cell.md.
"""

from __future__ import annotations

from importlib import resources

from vaplan.sim.operator_model import OperatorModel
from vaplan.sim.picking.pick_operators import make_cell_operators
from vaplan.sim.picking.pick_world import CONDITIONS, Cell, CellScene, generate_cell_scene

__all__ = ["Cell", "CellScene", "CONDITIONS", "generate_cell_scene", "OperatorModel", "make_cell_operators",
           "skeleton", "chain_skeleton", "CellModules", "teleop_session", "live_modules"]


def skeleton():
    """The shipped ``vaplan/1`` skeleton of the cell (bin_picking_skeleton.yaml)."""
    import vaplan

    text = resources.files(__package__).joinpath("bin_picking_skeleton.yaml").read_text()
    return vaplan.loads_task(text, source="bin_picking_skeleton.yaml")


def chain_skeleton():
    """The Ch. 2 chain form (bin_picking_chain.yaml) for the VAP (Alg. 2.1) experiment."""
    import vaplan

    text = resources.files(__package__).joinpath("bin_picking_chain.yaml").read_text()
    return vaplan.loads_task(text, source="bin_picking_chain.yaml")


def teleop_session(*, condition: str = "uncluttered", seed: int = 0, n_clutter: int | None = None):
    """A live teleop session on a cell of ``condition`` (:data:`vaplan.sim.CELLS`)."""
    from vaplan.sim.picking.pick_teleop import TeleopCell

    return TeleopCell(condition, seed=seed, n_clutter=n_clutter)


def live_modules(session, *, condition: str = "uncluttered", seed: int = 0, live_timeout: float | None = 600.0):
    """The cell's modules with the manual ones done by the person in ``session`` (:data:`vaplan.sim.CELLS`)."""
    from vaplan.sim.picking.pick_modules import CellModules

    return CellModules(condition, seed=seed, live=session, live_timeout=live_timeout)


def __getattr__(name):
    if name == "CellModules":
        from vaplan.sim.picking.pick_modules import CellModules

        return CellModules
    raise AttributeError(name)
