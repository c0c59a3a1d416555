"""Plans that depend on the scene: the value of scene analysis (docs/planners.md, "Contexts").

A task's ``contexts`` are scenes ``c`` with probabilities ``p_c`` (summing to 1), each changing some
parameters. For a plan ``pi`` let ``E_c(pi)`` be its expected cost in scene ``c``.

- **Per context**: the optimal plan of each scene and its ``E_c* = min_pi E_c(pi)``.
- **Blind**: the best single plan for the mixture, ``min_pi sum_c p_c E_c(pi)``: the optimum of the
  *mixture task*, a fixed start step that enters scene ``c``'s copy of the graph with probability
  ``p_c``, every copy's nodes labelled by the same subtasks (so one plan runs in all; the planners'
  exact optimum over repeated subtasks solves it).
- **Aware**: ``sum_c p_c E_c*``, what a perfect scene classifier achieves (each scene its own plan).
- **Value of scene analysis**: blind minus aware (>= 0), in cost units per trial.
- **At accuracy A**: a classifier right with probability ``A``, otherwise naming one of the other
  scenes, each equally likely; the plan of the predicted scene runs in the true one:
  ``E_A = sum_c p_c (A E_c(pi_c) + (1 - A) / (C - 1) sum_{c' != c} E_c(pi_c'))`` and the value at
  ``A`` is blind minus ``E_A`` (negative when such a classifier is worse than none; one scene:
  ``E_A`` is the aware value).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import MappingProxyType

from vaplan._checks import check_number
from vaplan.engine import expected_cost, json_number
from vaplan.errors import PlanError
from vaplan.model import Mode, Node, Outcome, Task, in_context
from vaplan.model._task import Group

__all__ = ["ContextPlan", "ContextsResult", "contexts", "mixture_task"]


@dataclass(frozen=True)
class ContextPlan:
    """A plan and its expected cost (in one scene, or over the mixture: the name ``blind``).

    Attributes
    ----------
    name : str
        The scene (``blind`` for the mixture).
    p : float
        Its probability (1 for the mixture).
    modes : dict of str to str
        The plan.
    expected_cost : float
        Its expected cost in the scene (over the mixture).
    """

    name: str
    p: float
    modes: dict[str, str]
    expected_cost: float


@dataclass(frozen=True)
class ContextsResult:
    """What ``vaplan contexts`` reports (module docstring); ``to_dict()`` is its JSON."""

    contexts: tuple[ContextPlan, ...]
    blind: ContextPlan
    aware_expected_cost: float
    value_of_scene_analysis: float
    accuracy: float | None = None
    expected_cost_at_accuracy: float | None = None
    value_at_accuracy: float | None = None

    def to_dict(self) -> dict:
        """``{"contexts": [{"name", "p", "modes", "expected_cost"}, ...], "blind": {"modes",
        "expected_cost"}, "aware_expected_cost", "value_of_scene_analysis"}``, plus ``accuracy`` and
        ``value_at_accuracy`` when an accuracy was given (never-finishing values ``null``)."""
        d: dict = {
            "contexts": [{"name": c.name, "p": c.p, "modes": dict(c.modes), "expected_cost": json_number(c.expected_cost)}
                         for c in self.contexts],
            "blind": {"modes": dict(self.blind.modes), "expected_cost": json_number(self.blind.expected_cost)},
            "aware_expected_cost": json_number(self.aware_expected_cost),
            "value_of_scene_analysis": _number(self.value_of_scene_analysis),
        }
        if self.accuracy is not None:
            d["accuracy"] = self.accuracy
            d["value_at_accuracy"] = _number(self.value_at_accuracy)
        return d


def _difference(a: float, b: float) -> float:
    """``a - b``, 0 when the two tie (the tie rule: the same value summed in another order)."""
    from vaplan.engine import ties

    return 0.0 if a == b or ties(a, b) else a - b


def _number(x: float | None) -> float | None:
    import math

    return None if x is None or not math.isfinite(x) else float(x)


def _cost(task: Task, modes: dict[str, str]) -> float:
    return expected_cost(task, modes=modes).expected_cost


def mixture_task(task: Task) -> Task:
    """The mixture task of ``task``'s contexts (module docstring): node ``c/n`` is node ``n`` in scene
    ``c``; a fixed start step ``__scene__`` enters each copy's start with probability ``p_c``.

    Parameters
    ----------
    task : Task
        A task with contexts.

    Returns
    -------
    Task
        The mixture task.
    """
    if not task.contexts:
        raise PlanError(f"{task.source or task.name}: the task declares no contexts")
    nodes: dict[str, Node] = {}

    def mode(m: Mode, pre: str) -> Mode:
        return replace(m, groups=tuple(replace(g, outcomes=tuple(replace(o, to=pre + o.to) for o in g.outcomes),
                                               failure_to=None if g.failure_to is None else pre + g.failure_to)
                                       for g in m.groups))

    entry = []
    for name, ctx in task.contexts.items():
        scene = in_context(task, name)
        pre = f"{name}/"
        for nid, n in scene.nodes.items():
            nodes[pre + nid] = replace(n, id=pre + nid,
                                       modes=MappingProxyType({k: mode(m, pre) for k, m in n.modes.items()}))
        if ctx.p > 0:
            entry.append(Outcome(pre + task.start, ctx.p))
    start = "__scene__"
    nodes = {start: Node(start, "fixed", modes=MappingProxyType({"fixed": Mode(0.0, (Group(tuple(entry)),))})),
             **nodes}
    return replace(task, name=f"{task.name} (mixture of contexts)", start=start, nodes=MappingProxyType(nodes),
                   contexts=MappingProxyType({}))


def contexts(task: Task, *, accuracy: float | None = None) -> ContextsResult:
    """The per-scene optima, the blind plan, the aware value and the value of scene analysis.

    Parameters
    ----------
    task : Task
        A task with ``contexts``.
    accuracy : float, optional
        A scene classifier's probability of being right, in [0, 1] (module docstring).

    Returns
    -------
    ContextsResult

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.planners import contexts
    >>> t = vaplan.loads_task('''
    ... name: glare
    ... contexts: {clear: {p: 0.7}, glare: {p: 0.3, changes: {'nodes.a.autonomous.next[0].p': 0.4}}}
    ... start: a
    ... subtasks: {P1: detect}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {cost: 1, next: [{to: g, p: 0.9}], failure_cost: 20},
    ...       manual: {cost: 5, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> res = contexts(t, accuracy=0.9)
    >>> [(c.name, c.modes["P1"], round(c.expected_cost, 9)) for c in res.contexts]
    [('clear', 'autonomous', 3.0), ('glare', 'manual', 5.0)]
    >>> res.blind.modes, round(res.aware_expected_cost, 9), round(res.value_of_scene_analysis, 9)
    ({'P1': 'manual'}, 3.6, 1.4)
    >>> round(res.value_at_accuracy, 9)
    1.02
    """
    from vaplan.planners.optimum import optimum

    if accuracy is not None:
        accuracy = check_number(accuracy, "accuracy", low=0, high=1, error=PlanError)
    mix = mixture_task(task)
    per: list[ContextPlan] = []
    scenes = {}
    for name, ctx in task.contexts.items():
        scene = in_context(task, name)
        scenes[name] = scene
        best = optimum(scene)
        per.append(ContextPlan(name, ctx.p, dict(best.modes), best.expected_cost))
    blind_best = optimum(mix)
    blind_modes = dict(blind_best.modes)
    blind_e: float = sum(c.p * _cost(scenes[c.name], blind_modes) for c in per if c.p > 0)
    aware = sum(c.p * c.expected_cost for c in per if c.p > 0)
    value = _difference(blind_e, aware)
    res = ContextsResult(tuple(per), ContextPlan("blind", 1.0, blind_modes, blind_e), aware, value)
    if accuracy is None:
        return res
    n = len(per)
    e_acc = 0.0
    for c in per:
        if c.p == 0:
            continue
        right = c.expected_cost
        if n == 1:
            e_acc += c.p * right
            continue
        wrong: float = sum(_cost(scenes[c.name], o.modes) for o in per if o.name != c.name) / (n - 1)
        e_acc += c.p * (accuracy * right + (1.0 - accuracy) * wrong if accuracy < 1 else right)
    return replace(res, accuracy=float(accuracy), expected_cost_at_accuracy=e_acc,
                   value_at_accuracy=_difference(blind_e, e_acc))
