"""The simulated picking cell of thesis Ch. 6: MuJoCo world, P1-P5 modules, operators,
outcome detection and the end-to-end experiment (:mod:`vaplan.sim.cell.experiment`).

See docs/picking_cell.md.
"""

from __future__ import annotations

import os
from importlib import resources

os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo picks its GL backend when first imported

from vaplan.sim.cell.operators import OperatorModel, make_cell_operators
from vaplan.sim.cell.world import CONDITIONS, Cell, CellScene, generate_cell_scene

__all__ = ["Cell", "CellScene", "CONDITIONS", "generate_cell_scene", "OperatorModel", "make_cell_operators",
           "skeleton", "chain_skeleton", "CellModules"]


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


def __getattr__(name):
    if name == "CellModules":
        from vaplan.sim.cell.modules import CellModules

        return CellModules
    raise AttributeError(name)
