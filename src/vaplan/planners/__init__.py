"""Planners: VAP+ levels (Alg. 3.1), the exact optimum, VAP (Alg. 2.1)."""

from vaplan.planners.optimum import METHODS, OptimumResult, optimum
from vaplan.planners.vap import VapLevel, VapResult, chain, select_module, vap
from vaplan.planners.vapplus import Level, LevelsResult, is_convex, levels, optimal_level

__all__ = [
    "Level", "LevelsResult", "levels", "is_convex", "optimal_level",
    "OptimumResult", "optimum", "METHODS",
    "VapLevel", "VapResult", "vap", "chain", "select_module",
]
