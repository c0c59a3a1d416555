"""VAP+ (thesis Alg. 3.1, Eq. 3.16-3.25): the greedy ladder of autonomy levels."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from vaplan._checks import clamp_probability
from vaplan.engine import CompiledTask, compile_task, json_number, ties
from vaplan.engine import kernels as K
from vaplan.engine.thesis import reading
from vaplan.model import Task

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.planners.optimum import OptimumResult

__all__ = ["Level", "LevelsResult", "levels", "ladder", "is_convex", "optimal_level", "affected_sets",
           "OPTIMUM_MAX_REPEATED"]

#: ``levels(with_optimum="auto")`` computes the global optimum unless more subtasks than this repeat
#: at several switchable nodes (branch and bound is exact but can then take long).
OPTIMUM_MAX_REPEATED = 16

@dataclass(frozen=True)
class Level:
    """One autonomy level of the VAP+ ladder (Alg. 3.1).

    Attributes
    ----------
    level : int
        The level, 0 (everything manual) to K.
    switched : str or None
        The subtask made autonomous to reach this level (None at level 0).
    autonomous : tuple of str
        The subtasks autonomous at this level.
    expected_cost : float
        E(start) of the level's plan (``inf``: it may never finish).
    success_probability : float
        The probability of reaching a goal under the plan.
    modes : Mapping of str to str
        The level's plan as subtask -> mode (every subtask with a choice).
    mode : str or None
        The mode ``switched`` moved to (None at level 0).
    """

    level: int
    switched: str | None
    autonomous: tuple[str, ...]  # switchable subtasks run autonomously, declaration order
    expected_cost: float  # E(start); inf when the level's plan may never finish
    success_probability: float = 1.0  # P(reach a goal) under the level's plan
    modes: Mapping[str, str] = dataclasses.field(default_factory=dict)
    mode: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    def to_dict(self) -> dict:
        """One entry of ``levels`` in ``vaplan levels --json``.

        Returns
        -------
        dict
            Keys ``level``, ``switched``, ``autonomous``, ``expected_cost`` (``null`` when infinite),
            ``success_probability`` and ``modes`` (subtask -> mode).
        """
        return {
            "level": self.level,
            "switched": self.switched,
            "autonomous": list(self.autonomous),
            "expected_cost": json_number(self.expected_cost),
            "success_probability": self.success_probability,
            "modes": dict(self.modes),
        }


@dataclass(frozen=True)
class LevelsResult:
    """The VAP+ ladder (Alg. 3.1). ``to_dict()`` is the JSON of ``vaplan levels --json``.

    Attributes
    ----------
    task : str
        The task's name.
    units : str or None
        The cost units the task declares.
    subtasks : tuple of str
        The switchable subtasks the ladder ranges over.
    fixed : dict of str to str
        Subtasks held fixed (name -> ``"autonomous"`` or ``"manual"``).
    levels : tuple of Level
        The K+1 levels, level 0 first.
    optimal_level : int
        The level with the lowest expected cost.
    convex : bool
        Whether the expected cost falls then rises along the ladder (one minimum).
    semantics : {"finish", "thesis"}
        The reading of the task file that produced it (:mod:`vaplan.engine.thesis`).
    global_optimum : OptimumResult or None
        The exact optimum over all 2^K plans, when :func:`levels` was asked for it.
    """

    task: str
    units: str | None
    subtasks: tuple[str, ...]
    fixed: dict[str, str]
    levels: tuple[Level, ...]
    optimal_level: int
    convex: bool
    semantics: str = "finish"
    global_optimum: OptimumResult | None = dataclasses.field(default=None, repr=False)

    @property
    def greedy_gap(self) -> float | None:
        """E of the optimal level minus the global optimum's (0 when they are equal, also when both
        plans never finish); None without :attr:`global_optimum`."""
        if self.global_optimum is None:
            return None
        a, b = self.optimal.expected_cost, self.global_optimum.expected_cost
        return 0.0 if a == b else a - b

    @property
    def costs(self) -> np.ndarray:
        return np.array([lv.expected_cost for lv in self.levels])

    @property
    def optimal(self) -> Level:
        return self.levels[self.optimal_level]

    def to_dict(self) -> dict:
        """The JSON of ``vaplan levels --json``.

        Returns
        -------
        dict
            Keys ``task``, ``units``, ``subtasks``, ``fixed``, ``levels`` (a list of
            :meth:`Level.to_dict`), ``optimal_level``, ``convex``, ``semantics``, ``global_optimum``
            (:meth:`OptimumResult.to_dict`, ``null`` when not computed) and ``greedy_gap`` (``null``
            when not computed, or when the plans' costs cannot be subtracted).
        """
        gap = self.greedy_gap
        return {
            "task": self.task,
            "units": self.units,
            "subtasks": list(self.subtasks),
            "fixed": dict(self.fixed),
            "levels": [lv.to_dict() for lv in self.levels],
            "optimal_level": self.optimal_level,
            "convex": self.convex,
            "semantics": self.semantics,
            "global_optimum": None if self.global_optimum is None else self.global_optimum.to_dict(),
            "greedy_gap": None if gap is None or not np.isfinite(gap) else float(gap),
        }

    def __repr__(self) -> str:
        cs = ", ".join(f"{c:.4g}" for c in self.costs)
        return f"LevelsResult(task={self.task!r}, costs=[{cs}], optimal_level={self.optimal_level}, convex={self.convex})"


def optimal_level(costs) -> int:
    """The lowest-cost level; among levels tying it, the highest.

    Parameters
    ----------
    costs : sequence of float
        E(start) per level, level 0 first.

    Returns
    -------
    int
        The optimal level.

    Examples
    --------
    >>> from vaplan.planners import optimal_level
    >>> optimal_level([10.0, 6.0, 6.0, 7.0])
    2
    """
    costs = list(costs)
    best = min(costs)
    return max(i for i, c in enumerate(costs) if ties(c, best) or c <= best)


def is_convex(costs) -> bool:
    """Whether a level curve is convex (Lemma 1, checked).

    Every second difference must satisfy ``c[L-1] - 2 c[L] + c[L+1] >= -1e-9 * max(1, |c[L]|)``;
    a curve with an infinite cost (a level that may never finish) is not convex.

    Parameters
    ----------
    costs : sequence of float
        E(start) per level, level 0 first.

    Returns
    -------
    bool

    Examples
    --------
    >>> from vaplan.planners import is_convex
    >>> is_convex([10.0, 6.0, 5.0, 7.0]), is_convex([10.0, 6.0, 8.0, 7.0])
    (True, False)
    """
    c = list(costs)
    if not all(np.isfinite(c)):
        return False
    return all(c[i - 1] - 2 * c[i] + c[i + 1] >= -1e-9 * max(1.0, abs(c[i])) for i in range(1, len(c) - 1))


def affected_sets(task: Task | None, ct: CompiledTask) -> tuple[np.ndarray, np.ndarray]:
    """Per switchable subtask, the nodes whose E can change when it switches.

    These are its switchable nodes and their ancestors, restricted to nodes reachable from start
    (what the incremental scorer of Alg. 3.1 re-evaluates; :func:`vaplan.engine.kernels.affected_sets`).

    Parameters
    ----------
    task : Task or None
        The task (not read: ``ct`` holds all that is needed).
    ct : CompiledTask
        ``task`` compiled.

    Returns
    -------
    indptr : numpy.ndarray
        CSR row pointers, one row per switchable subtask.
    indices : numpy.ndarray
        Node indices (evaluation order), ascending within each row.
    """
    return K.affected_sets(ct)


def levels(task: Task, *, method: str = "incremental", semantics: str = "finish",
           with_optimum: bool | str = False) -> LevelsResult:
    """Build all K+1 VAP+ levels (Alg. 3.1).

    Level 0 runs every switchable subtask manually. Level L+1 switches to autonomous the still-manual
    subtask whose switch gives the lowest E(start) (Eq. 3.16-3.25); ties go to the earlier declared
    subtask. The ladder goes on past the optimum to trace the whole curve.

    Parameters
    ----------
    task : Task
        The task.
    method : {"incremental", "naive"}, default "incremental"
        ``incremental`` re-evaluates only the nodes a candidate's switch can affect; ``naive``
        re-evaluates the whole graph for every candidate (the plain reading of Alg. 3.1).
    semantics : {"finish", "thesis"}, default "finish"
        The reading of the file (see :func:`vaplan.expected_cost`): ``thesis`` ends every failure
        at a constant cost, as Eq. 3.11-3.15 are printed (:mod:`vaplan.engine.thesis`).
    with_optimum : bool or "auto", default False
        Also compute the exact global optimum (:func:`vaplan.optimum`) for
        :attr:`LevelsResult.global_optimum` and the greedy gap; ``"auto"`` does so unless more than
        :data:`OPTIMUM_MAX_REPEATED` subtasks repeat at several switchable nodes (what ``vaplan
        levels`` does).

    Returns
    -------
    LevelsResult
        The K+1 levels, the optimal level and whether the curve is convex; with
        ``with_optimum="auto"``, ``to_dict()`` is the JSON of ``vaplan levels --json``.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> res = vaplan.levels(task)
    >>> len(res.levels) == len(task.switchable) + 1
    True
    """
    if method not in ("incremental", "naive"):
        from vaplan.errors import PlanError

        raise PlanError(f"unknown levels method {method!r}; choose from 'incremental', 'naive'")
    if with_optimum not in (True, False, "auto"):
        from vaplan._checks import reject
        from vaplan.errors import PlanError

        reject(with_optimum, "with_optimum", "True, False or 'auto'", shown=repr(with_optimum), error=PlanError)
    given = task
    task = reading(task, semantics)
    if task.multimode:
        from vaplan.planners.modes import mode_ladder

        res = _result(task, mode_ladder(task, method=method), semantics)
        if with_optimum:
            from vaplan.planners.optimum import optimum

            res = dataclasses.replace(res, global_optimum=optimum(given, semantics=semantics))
        return res
    ct = compile_task(task)
    res = _result(task, _with_modes(task, ladder(ct, method=method)), semantics)
    if with_optimum:
        from vaplan.planners.optimum import optimum, repeated_subtasks

        if with_optimum is True or len(repeated_subtasks(ct)) <= OPTIMUM_MAX_REPEATED:
            res = dataclasses.replace(res, global_optimum=optimum(given, semantics=semantics))
    return res


def ladder(ct: CompiledTask, *, method: str = "incremental") -> list[Level]:
    """The K+1 levels of Alg. 3.1 on a compiled task.

    What :func:`levels` lists, for callers that keep compiled arrays of their own, such as
    :class:`vaplan.analysis.OnlinePlanner`. The engine scores each level's candidates
    (:func:`vaplan.engine.kernels.ladder_scorer`: incrementally without loops, on the graph cut at
    the start when the loops are restarts and retries in place, by exact solves otherwise); this
    takes the greedy choice.

    Parameters
    ----------
    ct : CompiledTask
        The compiled task.
    method : {"incremental", "naive"}, default "incremental"
        How candidates are scored (see :func:`levels`).

    Returns
    -------
    list of Level
        Level 0 (all manual) to level K.
    """
    k = len(ct.switchable)
    plan = np.zeros(k, np.int8)
    sc = K.ladder_scorer(ct, method)
    result = [Level(0, None, (), *sc.level(plan))]
    remaining = list(range(k))
    for lv in range(1, k + 1):
        cand = np.asarray(remaining, np.int64)
        s = int(cand[_first_lowest(sc.scores(plan, cand))])
        plan[s] = 1
        remaining.remove(s)
        sc.commit(plan, s)
        auto = tuple(ct.switchable[i] for i in range(k) if plan[i])
        result.append(Level(lv, ct.switchable[s], auto, *sc.level(plan)))
    return result


def _with_modes(task: Task, result: list[Level]) -> list[Level]:
    """The levels with their plans as modes (``autonomous``/``manual`` per switchable subtask)."""
    from vaplan.model import AUTONOMOUS, MANUAL

    switchable = task.switchable
    out = []
    for lv in result:
        auto = set(lv.autonomous)
        out.append(Level(lv.level, lv.switched, lv.autonomous, lv.expected_cost, lv.success_probability,
                         modes={s: AUTONOMOUS if s in auto else MANUAL for s in switchable},
                         mode=None if lv.switched is None else AUTONOMOUS))
    return out


def _first_lowest(out) -> int:
    """The greedy choice (Eq. 3.25): the first candidate unless a later one is lower beyond the tie rule."""
    best = 0
    for c in range(1, len(out)):
        if out[c] < out[best] and not ties(out[c], out[best]):
            best = c
    return best


def _result(task: Task, result: list[Level], semantics: str = "finish") -> LevelsResult:
    costs = [r.expected_cost for r in result]
    return LevelsResult(
        task=task.name,
        units=task.units,
        subtasks=tuple(task.subtasks),
        fixed=dict(task.fixed_subtasks),
        levels=tuple(result),
        optimal_level=optimal_level(costs),
        convex=is_convex(costs),
        semantics=semantics,
    )
