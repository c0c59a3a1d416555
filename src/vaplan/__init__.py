"""vaplan: variable autonomy planning for human-robot teams.

Load a ``vaplan/1`` task graph, compute the expected cost of any plan, build the VAP+ ladder of
autonomy levels, find the exact optimum, and run VAP on sequential tasks::

    >>> import vaplan
    >>> task = vaplan.load_task("examples/disinfection.yaml")   # doctest: +SKIP
    >>> vaplan.levels(task).optimal_level                        # doctest: +SKIP
"""

from vaplan.engine import CostResult, expected_cost
from vaplan.errors import (
    InputError,
    MissingExtraError,
    NotAChainError,
    PlanError,
    TaskFormatError,
    VaplanError,
    VaplanWarning,
)
from vaplan.model import (
    Task,
    dump_task,
    load_task,
    loads_task,
    parse_task,
    task_to_dict,
    write_task,
)
from vaplan.planners import (
    Level,
    LevelsResult,
    OptimumResult,
    VapLevel,
    VapResult,
    levels,
    optimum,
    select_module,
    vap,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "Task", "load_task", "loads_task", "parse_task", "task_to_dict", "dump_task", "write_task",
    "CostResult", "expected_cost",
    "Level", "LevelsResult", "levels",
    "OptimumResult", "optimum",
    "VapLevel", "VapResult", "vap", "select_module",
    "VaplanError", "TaskFormatError", "PlanError", "NotAChainError", "InputError",
    "MissingExtraError", "VaplanWarning",
    "OnlinePlanner",
]


def __getattr__(name: str):
    # Heavier parts load on first use, so `import vaplan` stays light.
    if name == "OnlinePlanner":
        from vaplan.analysis.online import OnlinePlanner

        return OnlinePlanner
    raise AttributeError(f"module 'vaplan' has no attribute {name!r}")
