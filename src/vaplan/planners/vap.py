"""VAP (thesis Ch. 2, Eq. 2.5-2.7, Alg. 2.1) on sequential tasks.

The thesis states the threshold rule twice, inconsistently: Eq. 2.5 runs module ``i`` autonomously
when ``i < A_L``; Alg. 2.1 runs it manually when ``r_i < A_L``. We follow Eq. 2.5 and the level
definition: subtasks are ranked by autonomous success probability (highest first) and level ``A_L``
runs the ``A_L`` highest-ranked ones autonomously, so :func:`select_module` runs the autonomous module
exactly when the subtask's rank (0-based) is below ``A_L``.
"""

from __future__ import annotations

from dataclasses import dataclass

from vaplan.engine import expected_cost, json_number
from vaplan.errors import NotAChainError, PlanError
from vaplan.model import AUTONOMOUS, MANUAL, Task

__all__ = ["VapLevel", "VapResult", "vap", "chain", "select_module"]


@dataclass(frozen=True)
class VapLevel:
    level: int
    autonomous: tuple[str, ...]  # declaration order
    success_probability: float  # P(reach a goal); Eq. 2.6 on a chain without loops
    total_cost: float  # Eq. 2.7
    expected_cost: float  # E(start), Eq. 3.13-3.15

    def to_dict(self) -> dict:
        return {
            "level": self.level,
            "autonomous": list(self.autonomous),
            "success_probability": self.success_probability,
            "total_cost": self.total_cost,
            "expected_cost": json_number(self.expected_cost),
        }


@dataclass(frozen=True)
class VapResult:
    """``ranking``: subtasks by autonomous success probability, highest first (ties: declaration)."""

    ranking: tuple[str, ...]
    levels: tuple[VapLevel, ...]

    def to_dict(self) -> dict:
        return {"ranking": list(self.ranking), "levels": [lv.to_dict() for lv in self.levels]}

    def rank(self, subtask: str) -> int:
        return self.ranking.index(subtask)


def chain(task: Task) -> list[str]:
    """The node ids of a sequential task, start to goal, or :class:`NotAChainError` naming the rule.

    Rules: the one path from start to a goal covers every node; each non-goal node is a fixed step or
    an assignable node offering both modes; each mode is one group with one outcome; both modes of a
    node lead to the same next node; no subtask labels two nodes.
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
            if node.subtask in seen_sub:
                raise NotAChainError(
                    f"{src}: nodes.{nid}: subtask {node.subtask!r} is repeated (also at {seen_sub[node.subtask]})"
                )
            seen_sub[node.subtask] = nid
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
    """All K+1 VAP levels of a sequential task (Eq. 2.5-2.7).

    Level ``L`` runs the ``L`` subtasks with the highest autonomous success probability autonomously.
    ``success_probability`` is the product of the chosen modes' outcome probabilities over the
    assignable chain nodes (Eq. 2.6) -- computed as P(reach a goal) by the engine, which is the same on
    a chain without loops whose fixed steps always succeed, and stays right when failures restart
    (``failure_to``); ``total_cost`` the sum of their module costs (Eq. 2.7; outcome costs and fixed
    steps excluded); ``expected_cost`` is E(start) (``inf`` when the plan may never finish).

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
    p_auto = {n.subtask: n.modes[AUTONOMOUS].groups[0].outcomes[0].p for n in assignable}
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

    Returns ``"autonomous"`` or ``"manual"`` for a chain node (autonomous exactly when the subtask's
    rank is below ``A_L``), ``"fixed"`` for a fixed step; a goal or unknown node is a :class:`PlanError`.
    """
    if not isinstance(a_l, int) or isinstance(a_l, bool) or not 0 <= a_l <= len(result.ranking):
        raise PlanError(f"A_L must be an integer in [0, {len(result.ranking)}], got {a_l!r}")
    n = task.nodes.get(node)
    if n is None or n.is_goal:
        raise PlanError(f"{node!r} is not a chain step of {task.name!r}")
    if n.kind == "fixed":
        return "fixed"
    return AUTONOMOUS if result.rank(n.subtask) < a_l else MANUAL

