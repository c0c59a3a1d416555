"""Planners: VAP+ levels (Alg. 3.1), the exact optimum, VAP (Alg. 2.1)."""

from vaplan.parallel import register_warmup
from vaplan.planners.contexts import ContextPlan, ContextsResult, contexts, mixture_task
from vaplan.planners.modes import mode_ladder, mode_optimum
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
    "mode_ladder", "mode_optimum", "contexts", "ContextsResult", "ContextPlan", "mixture_task",
    "VapLevel", "VapResult", "vap", "chain", "select_module", "mislabel_probability", "success_posterior",
]


@register_warmup
def _warm_up() -> None:
    """The ladder and the exact optimum once on a toy task, as read from a file and as unpickled
    from its arrays (as a worker receives a task): loads their compiled kernels and the model's."""
    import pickle

    from vaplan.testing import toy_task

    task = toy_task("fitted")
    for t in (task, pickle.loads(pickle.dumps(task))):
        levels(t)
        optimum(t)
