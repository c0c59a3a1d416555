"""The exception tree of vaplan.

::

    VaplanError                      root; the CLI prints it as one line and exits 2
    ├── TaskFormatError(ValueError)  a task file breaks the vaplan/1 rules (file, place, problem)
    ├── PlanError(ValueError)        a plan names an unknown subtask, or a planner's precondition fails
    │   └── NotAChainError           VAP (Ch. 2) needs a sequential task; says which rule broke
    ├── InputError(ValueError)       any other bad input (CLI arguments, data files, configs)
    └── MissingExtraError(ImportError) an optional extra is not installed; says what to pip install

Anything else escaping to the CLI is a bug (exit 1). An error may stand for several problems
(:attr:`VaplanError.problems`, e.g. every broken place of a task file): ``str(err)`` is the first one
plus how many more there are; :meth:`VaplanError.lines` is one line per problem, then the count.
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
    "MAX_SHOWN",
]


#: Most problems of one input listed one per line (the rest are counted).
MAX_SHOWN = 20


class VaplanError(Exception):
    """Root of every error vaplan raises on purpose."""

    #: The problems this error stands for (itself alone unless several were found; at most
    #: :data:`MAX_SHOWN` are kept) and how many there were in all.
    problems: tuple[VaplanError, ...] = ()
    count: int = 1

    def lines(self) -> list[str]:
        """One line per problem (at most :data:`MAX_SHOWN`), then ``"<source>: N problems"`` when
        there are several; a single problem is its one line."""
        if self.count <= 1 or not self.problems:
            return [str(self)]
        out = [_one(p) for p in self.problems[:MAX_SHOWN]]
        shown = f" (the first {MAX_SHOWN} shown)" if self.count > MAX_SHOWN else ""
        source = getattr(self, "source", None)
        out.append(f"{source + ': ' if source else ''}{self.count} problems{shown}")
        return out


class _Located(VaplanError):
    """An error with a source (file name) and a place (key path or ``line N``)."""

    def __init__(self, message: str, *, source: str | None = None, place: str | None = None):
        self.message = message
        self.source = source
        self.place = place
        super().__init__(self.__str__())

    def __str__(self) -> str:
        parts = [p for p in (self.source, self.place) if p]
        first = ": ".join([*parts, self.message])
        if self.count > 1:
            return f"{first} (and {self.count - 1} more problem{'s' if self.count > 2 else ''})"
        return first

    @classmethod
    def several(cls, problems: list, count: int):
        """One error standing for ``problems`` (the first ones found, in order) of ``count`` in all."""
        first = problems[0]
        err = cls(first.message, source=first.source, place=first.place)
        err.problems = tuple(problems[:MAX_SHOWN])
        err.count = count
        err.args = (str(err),)
        return err


def _one(err: VaplanError) -> str:
    """A problem's own line (without the count of the others)."""
    if isinstance(err, _Located):
        return ": ".join([*(p for p in (err.source, err.place) if p), err.message])
    return str(err)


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
