"""Policies: which module runs at each node (thesis Alg. 2.1, Alg. 3.1, Sec. 5.1).

- :class:`FixedPlan` -- a set of autonomous subtasks, fixed for the run.
- :class:`VapThreshold` -- VAP (Alg. 2.1): the operator sets A_L before each subtask (step 4) and
  :func:`vaplan.select_module` picks the module from the subtask's rank (step 5).
- :class:`VapPlus` -- a level of the VAP+ ladder (Alg. 3.1), chosen or the optimal one.
- :class:`Adaptive` -- re-plans between subtasks when probabilities or costs change (Sec. 5.1: "shift
  the known costs and probabilities ... recalculate the expectations ... and then plan with a new
  level"), through an online planner; with ``mixed_initiative=True`` the change is a
  :class:`Proposal` the operator approves or declines.

A policy is bound to a task by the executive (:meth:`Policy.bind`); afterwards ``modes`` maps each
non-goal node to the mode it runs, ``plan`` is the autonomous subtasks (declaration order) and
``level`` the autonomy level (``None`` when the plan is not a level).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import vaplan
from vaplan._checks import check_choice, check_level, reject
from vaplan.engine import expected_cost, plan_vector
from vaplan.errors import PlanError
from vaplan.model import Task, modes_for_plan

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.planners import LevelsResult, VapResult
    from vaplan.runtime.executive import Executive

__all__ = [
    "Policy", "FixedPlan", "ContextAware", "VapThreshold", "VapPlus", "OperatorLevel", "Adaptive", "Proposal",
    "Planner", "RecomputePlanner", "default_planner", "modes_for_plan",
]


def _declared(task: Task, plan: Iterable[str]) -> tuple[str, ...]:
    s = set(plan)
    return tuple(x for x in task.switchable if x in s)


class Policy:
    """Base class. Subclasses set ``name`` and implement :meth:`_initial`; dynamic policies set
    ``dynamic = True`` and override :meth:`before_node` (called before every non-goal node)."""

    name: str = "policy"
    dynamic: bool = False

    def __init__(self) -> None:
        self.task: Task | None = None
        self.plan: tuple[str, ...] = ()
        self.level: int | None = None
        self.modes: dict[str, str] = {}

    def bind(self, task: Task) -> None:
        self.task = task
        plan, level = self._initial(task)
        self._set(plan, level)

    def _initial(self, task: Task) -> tuple[Iterable[str], int | None]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _set(self, plan: Iterable[str], level: int | None) -> None:
        assert self.task is not None
        self.plan = _declared(self.task, plan)
        self.level = level
        self.modes = modes_for_plan(self.task, self.plan)

    def start_trial(self, ex: Executive) -> None:
        """Called at the start of every trial."""

    def before_node(self, ex: Executive, node: str) -> None:
        """Called before each node when ``dynamic`` (between subtasks)."""

    def describe(self) -> dict[str, Any]:
        return {"policy": self.name, "level": self.level, "plan": list(self.plan)}


class FixedPlan(Policy):
    """Run ``autonomous`` subtasks autonomously, the rest manually, for the whole run (or a modes
    plan, subtask -> mode, each node running its mode or the offered one nearest in degree).

    Parameters
    ----------
    autonomous : iterable of str, or mapping of str to str, default ()
        The plan's autonomous subtasks, or a modes plan.
    level : int or None, default None
        The ladder level this plan is, recorded with the trials.
    """

    name = "fixed"

    def __init__(self, autonomous: Iterable[str] | Mapping[str, str] = (), *, level: int | None = None) -> None:
        super().__init__()
        self._given: dict[str, str] | None = dict(autonomous) if isinstance(autonomous, Mapping) else None
        self._auto = () if self._given is not None else tuple(autonomous)
        self._level = level

    def _initial(self, task):
        if self._given is not None:
            return (), self._level
        plan_vector(task, self._auto)  # unknown subtasks -> PlanError
        return self._auto, self._level

    def bind(self, task: Task) -> None:
        super().bind(task)
        if self._given is not None:
            _set_modes(self, task, self._given)


def _set_modes(policy: Policy, task: Task, plan: Mapping[str, str]) -> None:
    """Run the modes plan ``plan`` (``plan``: its subtasks at degree 1, as results report them)."""
    from vaplan.model import check_modes_plan, plan_autonomous

    full = check_modes_plan(task, plan)
    policy.modes = modes_for_plan(task, full)
    policy.plan = plan_autonomous(task, full)
    policy.modes_plan = full  # type: ignore[attr-defined]


class ContextAware(Policy):
    """Run the optimal plan of the scene a classifier names, chosen once per trial, at its start.

    Before each trial ``classify(observation)`` names one of the task's contexts, ``observation``
    being ``observe(executive)`` (default: the executive itself); the trial runs that context's plan:
    ``plans[name]``, by default its exact optimum (:func:`vaplan.planners.contexts`). Once per trial
    because a scene (the light, the clutter) holds for a trial, and a plan changed mid-trial would run
    modules chosen for two scenes. The named contexts are kept (``history``).

    Parameters
    ----------
    classify : callable
        ``classify(observation) -> context name``.
    observe : callable, optional
        ``observe(executive) -> observation`` (e.g. a camera image's saturated-pixel fraction).
    plans : mapping of str to mapping of str to str, optional
        Context name -> modes plan, in place of the per-context optima.
    """

    name = "context-aware"

    def __init__(self, classify: Callable[[Any], str], *, observe: Callable[[Any], Any] | None = None,
                 plans: Mapping[str, Mapping[str, str]] | None = None) -> None:
        super().__init__()
        self.classify = classify
        self.observe = observe
        self._plans_given = plans
        self.plans: dict[str, dict[str, str]] = {}
        self.context: str | None = None
        self.history: list[str] = []

    def _initial(self, task):
        if self._plans_given is not None:
            unknown = [c for c in self._plans_given if c not in task.contexts]
            if unknown:
                raise PlanError(f"plans: {unknown[0]!r} is not a context of {task.name!r}")
            self.plans = {c: dict(p) for c, p in self._plans_given.items()}
        else:
            from vaplan.planners import contexts

            self.plans = {c.name: dict(c.modes) for c in contexts(task).contexts}
        return (), None

    def bind(self, task: Task) -> None:
        super().bind(task)
        first = next(iter(self.plans), None)
        if first is not None:
            _set_modes(self, task, self.plans[first])

    def start_trial(self, ex: Executive) -> None:
        assert self.task is not None
        name = self.classify(self.observe(ex) if self.observe is not None else ex)
        if name not in self.plans:
            from vaplan._checks import did_you_mean

            raise PlanError(f"the classifier named {name!r}, not a context with a plan"
                            f"{did_you_mean(str(name), self.plans)} (contexts: {', '.join(self.plans)})")
        self.context = name
        self.history.append(name)
        _set_modes(self, self.task, self.plans[name])

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "context": self.context}


class VapPlus(Policy):
    """A level of the VAP+ ladder (Alg. 3.1): ``level`` an integer or ``"optimal"``.

    Parameters
    ----------
    level : int or "optimal", default "optimal"
        The ladder level to run (0 to K), or the optimal one.
    """

    name = "vap+"

    def __init__(self, level: int | str = "optimal") -> None:
        super().__init__()
        self._want = level
        self._ladder: LevelsResult | None = None  # the bound task's ladder

    def _initial(self, task):
        ladder = self._ladder = vaplan.levels(task)
        if isinstance(self._want, str):
            check_choice(self._want, "level", ["optimal"], error=PlanError)
            level = ladder.optimal_level
        else:
            level = self._check_level(self._want)
        return ladder.levels[level].autonomous, level

    @property
    def maximum(self) -> int:
        """The highest level of the bound task's ladder."""
        if self._ladder is None:
            raise PlanError("no task bound yet: the ladder is read when a trial starts")
        return len(self._ladder.levels) - 1

    def _check_level(self, level: Any) -> int:
        return check_level(level, self.maximum, error=PlanError)


class OperatorLevel(VapPlus):
    """VAP+ level chosen by the operator at run time (Alg. 3.1 ladder; Sec. 5.1's A_L proxy).

    The policy for tasks VAP cannot rank (not a chain): before each subtask the operator interface
    is asked for a level (:meth:`OperatorInterface.autonomy_level`); the plan of that ladder level
    runs from then on. Levels are checked as :class:`VapPlus` checks them.

    Parameters
    ----------
    level : int or "optimal", default "optimal"
        The level run until the operator first chooses one.
    """

    dynamic = True

    def before_node(self, ex, node):
        n = self.task.nodes[node]
        if n.kind != "assignable":
            return
        new = ex.operator.autonomy_level(self.level, maximum=self.maximum, subtask=n.subtask)
        if new is not None and new != self.level:
            new = self._check_level(new)
            old = self.level
            self._set(self._ladder.levels[new].autonomous, new)
            ex.log("level", {"from": old, "to": new, "node": node, "plan": list(self.plan)})


class VapThreshold(Policy):
    """VAP (Alg. 2.1) on a sequential task: before each subtask the operator may change A_L
    (step 4, through :meth:`OperatorInterface.autonomy_level`); :func:`vaplan.select_module` then runs
    the autonomous module iff the subtask's rank is below A_L (step 5).

    Parameters
    ----------
    a_l : int
        The operator's initial autonomy level ``A_L``.
    """

    name = "vap"
    dynamic = True

    def __init__(self, a_l: int) -> None:
        super().__init__()
        self.a_l = a_l
        self._vap: VapResult | None = None  # the bound task's VAP levels

    def _plan_of(self, a_l: int) -> tuple[str, ...]:
        if self._vap is None:
            raise PlanError("no task bound yet: the VAP ranking is read when a trial starts")
        return tuple(self._vap.ranking[:a_l])

    def _initial(self, task):
        self._vap = vaplan.vap(task)
        k = len(self._vap.ranking)
        self.a_l = check_level(self.a_l, k, name="A_L", error=PlanError)
        return self._plan_of(self.a_l), self.a_l

    def before_node(self, ex, node):
        n = self.task.nodes[node]
        if n.kind != "assignable":
            return
        new = ex.operator.autonomy_level(self.a_l, maximum=len(self._vap.ranking), subtask=n.subtask)
        if new is not None and new != self.a_l:
            new = check_level(new, len(self._vap.ranking), name="A_L", error=PlanError)
            old = self.a_l
            self.a_l = new
            self._set(self._plan_of(new), new)
            ex.log("level", {"from": old, "to": new, "node": node, "plan": list(self.plan)})
        mode = vaplan.select_module(self._vap, self.task, node, self.a_l)
        self.modes[node] = mode


@runtime_checkable
class Planner(Protocol):
    """What :class:`Adaptive` needs from an online planner (``vaplan.analysis.OnlinePlanner``)."""

    def update(self, values: Mapping[str, float]) -> Any: ...

    def levels(self) -> Any: ...

    def optimum(self) -> Any: ...


class RecomputePlanner:
    """The fallback online planner: apply the new values (``task.with_values``) and recompute the
    ladder (:func:`vaplan.levels`) and the optimum (:func:`vaplan.optimum`) from scratch.

    Parameters
    ----------
    task : Task
        The task planned for.
    """

    def __init__(self, task: Task) -> None:
        self.task = task

    def update(self, values: Mapping[str, float]) -> RecomputePlanner:
        self.task = self.task.with_values(dict(values))
        return self

    def levels(self):
        return vaplan.levels(self.task)

    def optimum(self):
        return vaplan.optimum(self.task)


def default_planner(task: Task) -> Planner:
    """The planner a mixed-initiative policy uses by default.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    Planner
        ``vaplan.OnlinePlanner(task)`` (``vaplan.analysis.OnlinePlanner``) when available, else
        :class:`RecomputePlanner`.
    """
    online = getattr(vaplan, "OnlinePlanner", None)
    if online is None:
        try:
            from vaplan.analysis import OnlinePlanner as online
        except ImportError:  # pragma: no cover - the analysis package is optional here
            online = None
    if online is not None:
        try:
            p = online(task)
            if isinstance(p, Planner):
                return p
        except TypeError:  # pragma: no cover - a different constructor
            pass
    return RecomputePlanner(task)


@dataclass(frozen=True)
class Proposal:
    """A plan change the planner proposes between subtasks (mixed initiative).

    Attributes
    ----------
    current_plan : tuple of str
        The autonomous subtasks now.
    proposed_plan : tuple of str
        The autonomous subtasks proposed.
    current_level : int or None
        The current plan's autonomy level, when it is one of the ladder's.
    proposed_level : int or None
        The proposed plan's level, likewise.
    current_cost : float
        E from here under the current plan.
    proposed_cost : float
        E from here under the proposed plan.
    changes : Mapping of str to float
        The parameter changes that led to the proposal.
    node : str or None
        The node the proposal was made at.
    """

    current_plan: tuple[str, ...]
    proposed_plan: tuple[str, ...]
    current_level: int | None
    proposed_level: int | None
    current_cost: float  # E(start) of the current plan under the new numbers
    proposed_cost: float
    changes: Mapping[str, float] = field(default_factory=dict)
    node: str | None = None

    def describe(self) -> str:
        change = "" if self.proposed_level is None else f"level {self.current_level} -> {self.proposed_level}, "
        return (f"{change}autonomous {{{', '.join(self.current_plan)}}} -> {{{', '.join(self.proposed_plan)}}}, "
                f"E {self.current_cost:.4g} -> {self.proposed_cost:.4g}")

    def to_dict(self) -> dict[str, Any]:
        """The JSON of a proposal (the ``detail`` of a proposal on the web run page).

        Returns
        -------
        dict
            Keys ``current_plan``, ``proposed_plan``, ``current_level``, ``proposed_level``,
            ``current_cost``, ``proposed_cost``, ``changes`` and ``node``.
        """
        return {"current_plan": list(self.current_plan), "proposed_plan": list(self.proposed_plan),
                "current_level": self.current_level, "proposed_level": self.proposed_level,
                "current_cost": self.current_cost, "proposed_cost": self.proposed_cost,
                "changes": dict(self.changes), "node": self.node}


class Adaptive(Policy):
    """Re-plan between subtasks when the numbers move (Sec. 5.1).

    New parameter values (key paths of :meth:`vaplan.model.Task.parameters`) arrive through
    :meth:`update` (thread-safe; e.g. from a predictor or the operator console) or from
    ``estimator(executive, node) -> {path: value}`` called before each node. They go to the online
    planner; if its plan differs from the current one the change is applied -- or, with
    ``mixed_initiative=True``, proposed to the operator (:meth:`OperatorInterface.propose`), who
    approves or declines; an unanswered proposal (after ``proposal_timeout`` seconds) is applied when
    ``on_timeout="apply"`` and dropped when ``"decline"`` (the default).

    Parameters
    ----------
    target : "optimal" | "optimum" | int
        ``optimal``: the optimal level of the VAP+ ladder; ``optimum``: the exact optimum
        (:func:`vaplan.optimum`); an integer: that ladder level.
    planner : Planner, optional
        Default :func:`default_planner` (``vaplan.OnlinePlanner`` when available).
    """

    name = "adaptive"
    dynamic = True

    def __init__(self, *, target: int | str = "optimal", planner: Planner | Callable[[Task], Planner] | None = None,
                 mixed_initiative: bool = False, proposal_timeout: float | None = 30.0,
                 on_timeout: str = "decline", estimator: Callable[[Executive, str], Mapping[str, float] | None] | None = None,
                 min_gain: float = 0.0) -> None:
        super().__init__()
        check_choice(on_timeout, "on_timeout", ("apply", "decline"), error=PlanError)
        if target not in ("optimal", "optimum") and (isinstance(target, bool) or not isinstance(target, int)):
            reject(target, "target", "'optimal', 'optimum' or a level number", error=PlanError)
        self.target = target
        self._planner_arg = planner
        self.planner: Planner | None = None
        self.mixed_initiative = mixed_initiative
        self.proposal_timeout = proposal_timeout
        self.on_timeout = on_timeout
        self.estimator = estimator
        self.min_gain = min_gain
        self._pending: list[tuple[str, float]] = []
        self._lock = threading.Lock()
        self.proposals: list[tuple[Proposal, str]] = []  # (proposal, "approved"|"declined"|"timeout-applied"|...)

    def _planned(self) -> tuple[tuple[str, ...], int | None]:
        planner = self.planner
        if planner is None:
            raise PlanError("no task bound yet: the planner is made when a trial starts")
        if self.target == "optimum":
            return tuple(planner.optimum().autonomous), None
        ladder = planner.levels()
        level = ladder.optimal_level if isinstance(self.target, str) else self.target  # the str left is "optimal"
        if not 0 <= level < len(ladder.levels):
            raise PlanError(f"level {level} is not in [0, {len(ladder.levels) - 1}]")
        return tuple(ladder.levels[level].autonomous), level

    def _initial(self, task):
        p = self._planner_arg
        if p is None:
            self.planner = default_planner(task)
        elif not isinstance(p, type) and isinstance(p, Planner):
            self.planner = p
        else:  # a class or factory taking the task
            self.planner = p(task)
        return self._planned()

    def update(self, values: Mapping[str, float]) -> None:
        """Queue new parameter values; they take effect before the next node."""
        with self._lock:
            self._pending.extend(dict(values).items())

    def before_node(self, ex, node):
        changes: dict[str, float] = {}
        with self._lock:
            if self._pending:
                changes.update(self._pending)
                self._pending.clear()
        if self.estimator is not None:
            changes.update(self.estimator(ex, node) or {})
        if not changes:
            return
        self.planner.update(changes)
        self.task = self.task.with_values(changes)
        plan, level = self._planned()
        if plan == self.plan:
            self._set(self.plan, level if self.level is not None else None)
            ex.log("update", {"node": node, "changes": changes, "plan": list(plan), "replanned": False})
            return
        cur = expected_cost(self.task, self.plan).expected_cost
        new = expected_cost(self.task, plan).expected_cost
        prop = Proposal(self.plan, plan, self.level, level, cur, new, changes, node)
        if cur - new < self.min_gain:
            self._set(self.plan, self.level)
            return
        if self.mixed_initiative:
            ans = ex.operator.propose(prop, timeout=self.proposal_timeout)
            if ans is None:
                verdict = "timeout-applied" if self.on_timeout == "apply" else "timeout-declined"
                apply = self.on_timeout == "apply"
            else:
                verdict, apply = ("approved", True) if ans else ("declined", False)
        else:
            verdict, apply = "applied", True
        self.proposals.append((prop, verdict))
        ex.log("proposal", dict(prop.to_dict(), verdict=verdict))
        if apply:
            self._set(plan, level)
        else:
            self._set(self.plan, self.level)  # modes follow the updated task
