"""Simulation: modules and operators sampled from a task file, Monte Carlo trials through the
real executive.

- :mod:`~vaplan.sim.modules` - simulated modules and operators (durations, learning);
- :mod:`~vaplan.sim.runner` - :func:`simulate`: Monte Carlo trials in chunks, locally or on Dask;
- :mod:`~vaplan.sim.scenes` - rendered bin-picking scenes for the perception tests (``sim`` extra);
- :mod:`vaplan.sim.cell` - the MuJoCo picking cell of Ch. 6 (docs/picking_cell.md);
- :mod:`vaplan.sim.disinfection` - the MuJoCo door-handle disinfection cell of Ch. 5
  (docs/disinfection_cell.md).
"""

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
