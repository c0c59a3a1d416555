"""Simulation: modules and operators sampled from a task file, Monte Carlo trials through the
real executive. ``vaplan.sim.cell`` (the MuJoCo picking cell) is documented in docs/picking_cell.md."""

from vaplan.sim.modules import (
    DURATIONS,
    SimulatedModules,
    SimulatedOperator,
    duration_sampler,
    make_operators,
)
from vaplan.sim.runner import (
    CHUNK,
    PolicySpec,
    SimulationResult,
    make_policy,
    simulate,
    summarize_store,
)

__all__ = [
    "SimulatedModules", "SimulatedOperator", "make_operators", "duration_sampler", "DURATIONS",
    "simulate", "SimulationResult", "PolicySpec", "make_policy", "summarize_store", "CHUNK",
]
