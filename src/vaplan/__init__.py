"""vaplan: variable autonomy planning for human-robot teams.

Load a ``vaplan/1`` task graph, compute the expected cost of any plan, build the VAP+ ladder of
autonomy levels, find the exact optimum, and run VAP on sequential tasks::

    >>> import vaplan
    >>> task = vaplan.load_task("examples/disinfection.yaml")   # doctest: +SKIP
    >>> vaplan.levels(task).optimal_level                        # doctest: +SKIP

The names below load on first use (``import vaplan`` imports no numerical library): the model and
errors cost a few milliseconds, the engine and planners bring numpy in when first touched.
"""

from __future__ import annotations

import importlib

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (type checkers read it as True)
__version__ = "0.1.0"

#: Public name -> the module that defines it (loaded on first attribute access).
_LAZY: dict[str, str] = {
    **dict.fromkeys(("Task", "load_task", "loads_task", "parse_task", "task_to_dict", "dump_task", "write_task"),
                    "vaplan.model"),
    **dict.fromkeys(("CostResult", "expected_cost"), "vaplan.engine"),
    **dict.fromkeys(("Level", "LevelsResult", "levels", "OptimumResult", "optimum", "VapLevel", "VapResult", "vap",
                     "select_module", "contexts", "ContextsResult"), "vaplan.planners"),
    **dict.fromkeys(("VaplanError", "TaskFormatError", "PlanError", "NotAChainError", "InputError",
                     "MissingExtraError", "VaplanWarning"), "vaplan.errors"),
    "OnlinePlanner": "vaplan.analysis.online",
}

__all__ = [
    "__version__",
    "Task", "load_task", "loads_task", "parse_task", "task_to_dict", "dump_task", "write_task",
    "CostResult", "expected_cost",
    "Level", "LevelsResult", "levels",
    "OptimumResult", "optimum",
    "contexts", "ContextsResult",
    "VapLevel", "VapResult", "vap", "select_module",
    "VaplanError", "TaskFormatError", "PlanError", "NotAChainError", "InputError",
    "MissingExtraError", "VaplanWarning",
    "OnlinePlanner",
]


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'vaplan' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # pragma: no cover - what type checkers and IDEs see
    from vaplan.analysis.online import OnlinePlanner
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
        ContextsResult,
        Level,
        LevelsResult,
        OptimumResult,
        VapLevel,
        VapResult,
        contexts,
        levels,
        optimum,
        select_module,
        vap,
    )
