"""Simulation: modules sampled from a task file, Monte Carlo trials through the real executive, and
the framework the MuJoCo cells are instances of.

Sampled from a task file:

- :mod:`~vaplan.sim.sampled` - simulated modules and operators (durations, learning);
- :mod:`~vaplan.sim.runner` - :func:`simulate`: Monte Carlo trials in chunks, locally or on Dask;
- :mod:`~vaplan.sim.scenes` - rendered bin-picking scenes for the perception tests (``sim`` extra).

The cell framework (a cell is a package with a world, its modules and a judge):

- :mod:`~vaplan.sim.provider` - :class:`CellProvider`, the module provider base: the trial world's
  lifecycle, seeds, the verdict -> Success / Retry / Fault tail, recovery, the live hook;
- :mod:`~vaplan.sim.operator_model` - :class:`OperatorModel`, the simulated operator;
- :mod:`~vaplan.sim.trial_runner` - :class:`TrialRunner` and :class:`TrialBatch`: an experiment's
  trials on :mod:`vaplan.parallel`;
- :mod:`~vaplan.sim.phases` - fit, ladder, validation and the summary every experiment shares;
- :mod:`~vaplan.sim.reporting` - the reports' curves; :mod:`~vaplan.sim.cells` - :data:`CELLS`;
- :mod:`~vaplan.sim.seeds` - :func:`seed_of`.

The cells: :mod:`vaplan.sim.picking` (Ch. 6, docs/picking_cell.md) and
:mod:`vaplan.sim.disinfection` (Ch. 5, docs/disinfection_cell.md).

MuJoCo renders offscreen: ``MUJOCO_GL`` defaults to ``egl`` (Mesa's software EGL), set here, before
any cell imports MuJoCo; set ``MUJOCO_GL=osmesa`` before the first import to use OSMesa instead.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo picks its GL backend when it is first imported

_NAMES = {
    "vaplan.sim.sampled": ("DURATIONS", "SimulatedModules", "SimulatedOperator", "duration_sampler",
                           "make_operators"),
    "vaplan.sim.runner": ("CHUNK", "PolicySpec", "SimulationResult", "make_policy", "simulate", "summarize_store"),
    "vaplan.sim.seeds": ("seed_of",),
    "vaplan.sim.operator_model": ("OperatorModel", "PERSISTENCE"),
    "vaplan.sim.provider": ("CellProvider", "TrialState", "LiveSession"),
    "vaplan.sim.trial_runner": ("TrialBatch", "TrialRunner", "run_batch", "open_run", "trial_chunks", "events_of"),
    "vaplan.sim.phases": ("ExperimentResult", "Validation", "fit_and_validate", "pool_by_subtask", "module_numbers",
                          "trial_outcomes", "write_summary", "print_progress"),
    "vaplan.sim.reporting": ("fmt", "svg_curves", "level_curves"),
    "vaplan.sim.cells": ("CELLS", "CellEntry", "register_cell", "cell_entry"),
}
_WHERE = {name: module for module, names in _NAMES.items() for name in names}

__all__ = list(_WHERE)


def __getattr__(name):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'vaplan.sim' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
