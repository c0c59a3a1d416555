"""VAP (thesis Ch. 2, Eq. 2.5-2.7, Alg. 2.1) on sequential tasks.

The thesis states the threshold rule twice, inconsistently: Eq. 2.5 runs module ``i`` autonomously
when ``i < A_L``; Alg. 2.1 runs it manually when ``r_i < A_L``. We follow Eq. 2.5 and the level
definition: subtasks are ranked by autonomous success probability (highest first) and level ``A_L``
runs the ``A_L`` highest-ranked ones autonomously, so :func:`select_module` runs the autonomous module
exactly when the subtask's rank (0-based) is below ``A_L``.
"""

from __future__ import annotations

from dataclasses import dataclass

from vaplan._checks import check_level, clamp_probability
from vaplan.engine import expected_cost, json_number
from vaplan.errors import NotAChainError, PlanError
from vaplan.model import AUTONOMOUS, MANUAL, Node, Task

__all__ = ["VapLevel", "VapResult", "vap", "chain", "select_module"]


@dataclass(frozen=True)
class VapLevel:
    """One VAP level (Alg. 2.1): the ``level`` highest-ranked subtasks autonomous.

    Attributes
    ----------
    level : int
        The operator's autonomy level ``A_L``.
    autonomous : tuple of str
        The subtasks autonomous at this level.
    success_probability : float
        P(reach a goal) under the plan (Eq. 2.6 on a chain without loops).
    total_cost : float
        The sum of the chosen modules' costs (Eq. 2.7).
    expected_cost : float
        E(start) of the plan (``inf``: it may never finish).
    """
    level: int
    autonomous: tuple[str, ...]  # declaration order
    success_probability: float  # P(reach a goal); Eq. 2.6 on a chain without loops
    total_cost: float  # Eq. 2.7
    expected_cost: float  # E(start), Eq. 3.13-3.15

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    def to_dict(self) -> dict:
        """One entry of ``levels`` in ``vaplan vap --json``.

        Returns
        -------
        dict
            Keys ``level``, ``autonomous``, ``success_probability``, ``total_cost`` and
            ``expected_cost`` (``null`` when infinite).
        """
        return {
            "level": self.level,
            "autonomous": list(self.autonomous),
            "success_probability": self.success_probability,
            "total_cost": self.total_cost,
            "expected_cost": json_number(self.expected_cost),
        }


@dataclass(frozen=True)
class VapResult:
    """The VAP ranking and its levels (Alg. 2.1).

    Attributes
    ----------
    ranking : tuple of str
        Subtasks by autonomous success probability, highest first (ties: declaration order).
    levels : tuple of VapLevel
        One level per prefix of ``ranking``, level 0 first.
    """

    ranking: tuple[str, ...]
    levels: tuple[VapLevel, ...]

    def to_dict(self) -> dict:
        """The JSON of ``vaplan vap --json``.

        Returns
        -------
        dict
            Keys ``ranking`` and ``levels`` (a list of :meth:`VapLevel.to_dict`).
        """
        return {"ranking": list(self.ranking), "levels": [lv.to_dict() for lv in self.levels]}

    def rank(self, subtask: str) -> int:
        return self.ranking.index(subtask)


def chain(task: Task) -> list[str]:
    """The node ids of a sequential task, start to goal.

    Rules: the one path from start to a goal covers every node; each non-goal node is a fixed step or
    an assignable node offering both modes; each mode is one group with one outcome; both modes of a
    node lead to the same next node; no subtask labels two nodes.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    list of str
        The chain's node ids in order.

    Raises
    ------
    NotAChainError
        Naming the rule the task breaks.
    """
    src = task.source or task.name
    path = [task.start]
    seen_sub: dict[str, str] = {}
    while True:
        nid = path[-1]
        node = task.nodes[nid]
        if node.is_goal:
            break
        if node.kind == "assignable":
            if not node.switchable:
                raise NotAChainError(f"{src}: nodes.{nid}: a chain node must offer both autonomous and manual modes")
            sub = _subtask(node)
            if sub in seen_sub:
                raise NotAChainError(f"{src}: nodes.{nid}: subtask {sub!r} is repeated (also at {seen_sub[sub]})")
            seen_sub[sub] = nid
        targets = []
        for mname, m in node.modes.items():
            if len(m.groups) != 1 or len(m.groups[0].outcomes) != 1:
                raise NotAChainError(f"{src}: nodes.{nid}.{mname}: a chain mode must have one group with one outcome")
            targets.append(m.groups[0].outcomes[0].to)
        if len(set(targets)) != 1:
            raise NotAChainError(f"{src}: nodes.{nid}: both modes must lead to the same next node")
        path.append(targets[0])
    off = [n for n in task.nodes if n not in set(path)]
    if off:
        raise NotAChainError(f"{src}: nodes.{off[0]}: node is off the path from start to the goal")
    return path


def vap(task: Task) -> VapResult:
    """All K+1 VAP levels of a sequential task (Alg. 2.1, Eq. 2.5-2.7).

    Level ``L`` runs the ``L`` subtasks with the highest autonomous success probability autonomously.
    ``success_probability`` is the product of the chosen modes' outcome probabilities over the
    assignable chain nodes (Eq. 2.6) -- computed as P(reach a goal) by the engine, which is the same on
    a chain without loops whose fixed steps always succeed, and stays right when failures restart
    (``failure_to``); ``total_cost`` the sum of their module costs (Eq. 2.7; outcome costs and fixed
    steps excluded); ``expected_cost`` is E(start) (``inf`` when the plan may never finish).

    Parameters
    ----------
    task : Task
        A sequential task (see :func:`chain`).

    Returns
    -------
    VapResult
        The ranking and the K+1 levels.

    Raises
    ------
    NotAChainError
        When the task is not a chain.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "pick_and_place_vap.yaml")
    >>> res = vaplan.vap(task)
    >>> res.levels[0].autonomous
    ()
    """
    path = chain(task)
    assignable = [task.nodes[n] for n in path if task.nodes[n].kind == "assignable"]
    order = {s: i for i, s in enumerate(task.subtasks)}
    p_auto = {_subtask(n): n.modes[AUTONOMOUS].groups[0].outcomes[0].p for n in assignable}
    ranking = tuple(sorted(p_auto, key=lambda s: (-p_auto[s], order[s])))
    out = []
    for lv in range(len(ranking) + 1):
        auto = set(ranking[:lv])
        cost = 0.0
        for n in assignable:
            cost += n.modes[AUTONOMOUS if n.subtask in auto else MANUAL].cost
        declared = tuple(s for s in task.subtasks if s in auto)
        res = expected_cost(task, declared)
        out.append(VapLevel(lv, declared, res.success_probability, cost, res.expected_cost))
    return VapResult(ranking, tuple(out))


def select_module(result: VapResult, task: Task, node: str, a_l: int) -> str:
    """Alg. 2.1's run-time selector: which module runs at ``node`` under the operator's ``A_L``.

    Parameters
    ----------
    result : VapResult
        The ranking (:func:`vap`).
    task : Task
        The task ``result`` was computed for.
    node : str
        The node about to run.
    a_l : int
        The operator's autonomy level.

    Returns
    -------
    str
        ``"autonomous"`` or ``"manual"`` for a chain node (autonomous exactly when the subtask's
        rank is below ``A_L``), ``"fixed"`` for a fixed step.

    Raises
    ------
    vaplan.errors.PlanError
        For a goal or unknown node, or an ``A_L`` outside ``[0, K]``.
    """
    a_l = check_level(a_l, len(result.ranking), name="A_L", error=PlanError)
    n = task.nodes.get(node)
    if n is None or n.is_goal:
        raise PlanError(f"{node!r} is not a chain step of {task.name!r}")
    if n.kind == "fixed":
        return "fixed"
    return AUTONOMOUS if result.rank(_subtask(n)) < a_l else MANUAL


def _subtask(node: Node) -> str:
    """The subtask of an assignable node (the model gives every assignable node one)."""
    assert node.subtask is not None, node
    return node.subtask

