"""Planners: VAP+ levels (Alg. 3.1), the exact optimum, VAP (Alg. 2.1)."""

from vaplan.planners.optimum import METHODS, OptimumResult, optimum, repeated_subtasks
from vaplan.planners.vap import (
    VapLevel,
    VapResult,
    chain,
    mislabel_probability,
    select_module,
    success_posterior,
    vap,
)
from vaplan.planners.vapplus import (
    Level,
    LevelsResult,
    affected_sets,
    is_convex,
    ladder,
    levels,
    optimal_level,
)

__all__ = [
    "Level", "LevelsResult", "levels", "ladder", "is_convex", "optimal_level", "affected_sets",
    "OptimumResult", "optimum", "METHODS", "repeated_subtasks",
    "VapLevel", "VapResult", "vap", "chain", "select_module", "mislabel_probability", "success_posterior",
]
