"""The exception tree of vaplan.

::

    VaplanError                      root; the CLI prints it as one line and exits 2
    ├── TaskFormatError(ValueError)  a task file breaks the vaplan/1 rules (file, place, problem)
    ├── PlanError(ValueError)        a plan names an unknown subtask, or a planner's precondition fails
    │   └── NotAChainError           VAP (Ch. 2) needs a sequential task; says which rule broke
    ├── InputError(ValueError)       any other bad input (CLI arguments, data files, configs)
    └── MissingExtraError(ImportError) an optional extra is not installed; says what to pip install

Anything else escaping to the CLI is a bug (exit 1).
"""

from __future__ import annotations

__all__ = [
    "VaplanError",
    "TaskFormatError",
    "PlanError",
    "NotAChainError",
    "InputError",
    "MissingExtraError",
    "VaplanWarning",
]


class VaplanError(Exception):
    """Root of every error vaplan raises on purpose."""


class _Located(VaplanError):
    """An error with a source (file name) and a place (key path or ``line N``)."""

    def __init__(self, message: str, *, source: str | None = None, place: str | None = None):
        self.message = message
        self.source = source
        self.place = place
        super().__init__(self.__str__())

    def __str__(self) -> str:
        parts = [p for p in (self.source, self.place) if p]
        return ": ".join([*parts, self.message])


class TaskFormatError(_Located, ValueError):
    """A task file violates the ``vaplan/1`` format.

    ``str(err)`` is ``"<file>: <key path>: <problem>"``, e.g.
    ``tasks/pick.yaml: nodes.grasp.autonomous.next[1].p: must be in (0, 1], got 1.2``.
    """


class InputError(_Located, ValueError):
    """Bad input other than a task file: CLI arguments, trial logs, configuration files."""


class PlanError(VaplanError, ValueError):
    """A plan or planner request is invalid for this task."""


class NotAChainError(PlanError):
    """The task is not a sequential chain as VAP (Ch. 2) requires."""


class MissingExtraError(VaplanError, ImportError):
    """An optional dependency is missing; the message says which extra to install."""

    def __init__(self, module: str, extra: str):
        self.module = module
        self.extra = extra
        super().__init__(f"{module} is not installed: pip install 'vaplan[{extra}]'")


class VaplanWarning(UserWarning):
    """Non-fatal findings (unreachable nodes, unused subtasks, thin data)."""


def require(module: str, extra: str):
    """Import an optional dependency or raise :class:`MissingExtraError` with an install hint."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingExtraError(module, extra) from exc
