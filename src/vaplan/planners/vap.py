"""VAP (thesis Ch. 2, Eq. 2.3-2.7, Alg. 2.1) on sequential tasks.

The thesis states the threshold rule twice, inconsistently: Eq. 2.5 runs module ``i`` autonomously
when ``i < A_L``; Alg. 2.1 runs it manually when ``r_i < A_L``. We follow Eq. 2.5 and the level
definition: subtasks are ranked by autonomous success probability (highest first) and level ``A_L``
runs the ``A_L`` highest-ranked ones autonomously, so :func:`select_module` runs the autonomous module
exactly when the subtask's rank (0-based) is below ``A_L``.

Eq. 2.3-2.4 (the probability that two adjacent subtasks are ranked in the wrong order, given the
uncertainty of their autonomous success probabilities) are computed from the posteriors a fitted
file's annotations give (:func:`mislabel_probability`): Beta distributions with the conventions of
:mod:`vaplan.analysis.uncertainty`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan._checks import check_level, clamp_probability
from vaplan.engine import expected_cost, json_number
from vaplan.engine.thesis import reading
from vaplan.errors import NotAChainError, PlanError
from vaplan.model import AUTONOMOUS, MANUAL, Mode, Node, Task

__all__ = ["VapLevel", "VapResult", "vap", "chain", "select_module", "mislabel_probability",
           "success_posterior"]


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
        P(reach a goal) under the plan, in the reading that produced the result (to finish:
        1 when every failure restarts).
    total_cost : float
        The sum of the chosen modules' costs (Eq. 2.7).
    expected_cost : float
        E(start) of the plan (``inf``: it may never finish).
    one_pass_probability : float
        Eq. 2.6: the product of the chosen modules' success probabilities over the chain's
        subtasks, the probability that one pass through them succeeds (fixed steps are not in it).
    """
    level: int
    autonomous: tuple[str, ...]  # declaration order
    success_probability: float  # P(reach a goal)
    total_cost: float  # Eq. 2.7
    expected_cost: float  # E(start), Eq. 3.13-3.15
    one_pass_probability: float = 1.0  # Eq. 2.6

    def __post_init__(self) -> None:
        object.__setattr__(self, "success_probability", clamp_probability(self.success_probability))

    def to_dict(self) -> dict:
        """One entry of ``levels`` in ``vaplan vap --json``.

        Returns
        -------
        dict
            Keys ``level``, ``autonomous``, ``one_pass_probability`` (Eq. 2.6),
            ``success_probability``, ``total_cost`` and ``expected_cost`` (``null`` when infinite).
        """
        return {
            "level": self.level,
            "autonomous": list(self.autonomous),
            "one_pass_probability": self.one_pass_probability,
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
    mislabel : tuple of (float or None)
        Eq. 2.4 per adjacent pair of ``ranking`` (``ranking[r]``, ``ranking[r + 1]``): the
        probability that their autonomous success probabilities are in the other order, from the
        posteriors of the file's annotations (:func:`success_posterior`); None when one of the two
        has none.
    semantics : {"finish", "thesis"}
        The reading of the task file that produced it (:mod:`vaplan.engine.thesis`).
    """

    ranking: tuple[str, ...]
    levels: tuple[VapLevel, ...]
    mislabel: tuple[float | None, ...] = ()
    semantics: str = "finish"

    def to_dict(self) -> dict:
        """The JSON of ``vaplan vap --json``.

        Returns
        -------
        dict
            Keys ``ranking``, ``levels`` (a list of :meth:`VapLevel.to_dict`), ``mislabel`` (a list
            of ``{"higher", "lower", "probability"}``, Eq. 2.4; ``probability`` ``null`` without
            posteriors) and ``semantics``.
        """
        pairs = [{"higher": a, "lower": b, "probability": p}
                 for a, b, p in zip(self.ranking, self.ranking[1:], self.mislabel, strict=False)]
        return {"ranking": list(self.ranking), "levels": [lv.to_dict() for lv in self.levels],
                "mislabel": pairs, "semantics": self.semantics}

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

    def broken(place: str, rule: str) -> NotAChainError:
        return NotAChainError(f"{src}: {place}: VAP needs a chain (Ch. 2): {rule}; "
                              "`vaplan levels` (VAP+, Ch. 3) plans any task")

    path = [task.start]
    seen_sub: dict[str, str] = {}
    while True:
        nid = path[-1]
        node = task.nodes[nid]
        if node.is_goal:
            break
        if node.kind == "assignable":
            if not node.switchable:
                raise broken(f"nodes.{nid}", "a chain node must offer both autonomous and manual modes")
            sub = _subtask(node)
            if sub in seen_sub:
                raise broken(f"nodes.{nid}", f"subtask {sub!r} is repeated (also at {seen_sub[sub]})")
            seen_sub[sub] = nid
        targets = []
        for mname, m in node.modes.items():
            if len(m.groups) != 1 or len(m.groups[0].outcomes) != 1:
                raise broken(f"nodes.{nid}.{mname}", "a chain mode must have one group with one outcome")
            targets.append(m.groups[0].outcomes[0].to)
        if len(set(targets)) != 1:
            raise broken(f"nodes.{nid}", "both modes must lead to the same next node")
        path.append(targets[0])
    off = [n for n in task.nodes if n not in set(path)]
    if off:
        raise broken(f"nodes.{off[0]}", "node is off the path from start to the goal")
    return path


def vap(task: Task, *, semantics: str = "finish") -> VapResult:
    """All K+1 VAP levels of a sequential task (Alg. 2.1, Eq. 2.3-2.7).

    Level ``L`` runs the ``L`` subtasks with the highest autonomous success probability autonomously.
    ``one_pass_probability`` is Eq. 2.6, the product of the chosen modes' outcome probabilities over
    the chain's subtasks; ``success_probability`` is P(reach a goal) computed by the engine (the same
    as Eq. 2.6 times the fixed steps' probabilities when every failure ends the task, 1 when every
    failure restarts); ``total_cost`` the sum of the chosen module costs (Eq. 2.7; outcome costs and
    fixed steps excluded); ``expected_cost`` is E(start) (``inf`` when the plan may never finish).
    ``mislabel`` is Eq. 2.4 for each adjacent pair of the ranking.

    Parameters
    ----------
    task : Task
        A sequential task (see :func:`chain`).
    semantics : {"finish", "thesis"}, default "finish"
        The reading of the file for ``success_probability`` and ``expected_cost`` (see
        :func:`vaplan.expected_cost`; :mod:`vaplan.engine.thesis`).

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
    evaluated = reading(task, semantics)
    assignable = [task.nodes[n] for n in path if task.nodes[n].kind == "assignable"]
    order = {s: i for i, s in enumerate(task.subtasks)}
    p_auto = {_subtask(n): n.modes[AUTONOMOUS].groups[0].outcomes[0].p for n in assignable}
    ranking = tuple(sorted(p_auto, key=lambda s: (-p_auto[s], order[s])))
    out = []
    for lv in range(len(ranking) + 1):
        auto = set(ranking[:lv])
        cost = 0.0
        one_pass = 1.0
        for n in assignable:
            mode = n.modes[AUTONOMOUS if n.subtask in auto else MANUAL]
            cost += mode.cost
            one_pass *= mode.groups[0].outcomes[0].p
        declared = tuple(s for s in task.subtasks if s in auto)
        res = expected_cost(evaluated, declared)
        out.append(VapLevel(lv, declared, res.success_probability, cost, res.expected_cost, one_pass))
    posterior = {_subtask(n): success_posterior(n.modes[AUTONOMOUS]) for n in assignable}
    mislabel = []
    for hi, lo in zip(ranking, ranking[1:], strict=False):
        a, b = posterior[hi], posterior[lo]
        mislabel.append(None if a is None or b is None else mislabel_probability(a, b))
    return VapResult(ranking, tuple(out), tuple(mislabel), semantics)


def success_posterior(mode: Mode) -> tuple[float, float] | None:
    """The Beta posterior ``(alpha, beta)`` of a one-outcome mode's success probability.

    The conventions of :mod:`vaplan.analysis.uncertainty`: from the outcome's ``p_ci`` by moment
    matching (a 95 % interval of width ``w`` has ``sd = w / 3.92``, ``n_eff = p (1 - p) / sd^2 - 1``,
    ``alpha = p n_eff``), else from the execution count ``n`` of the group or the mode
    (``alpha = n p + 0.5``, ``beta = n (1 - p) + 0.5``).

    Parameters
    ----------
    mode : Mode
        A mode with one group and one outcome (a chain mode).

    Returns
    -------
    (float, float) or None
        ``(alpha, beta)``, or None when the annotations give no uncertainty (a point value).
    """
    g = mode.groups[0]
    o = g.outcomes[0]
    ci = o.annotations.get("p_ci")
    if ci is not None and 0.0 < o.p < 1.0:
        sd = (float(ci[1]) - float(ci[0])) / 3.92
        n_eff = o.p * (1.0 - o.p) / sd**2 - 1.0 if sd > 0 else 0.0
        if n_eff > 0:
            n_eff = max(n_eff, 1e-3)
            return o.p * n_eff, (1.0 - o.p) * n_eff
    count = g.annotations.get("n", mode.annotations.get("n"))
    if count:
        return float(count) * o.p + 0.5, float(count) * (1.0 - o.p) + 0.5
    return None


def mislabel_probability(higher: tuple[float, float], lower: tuple[float, float], *, points: int = 4001) -> float:
    """Eq. 2.4: the probability that two subtasks are ranked in the wrong order.

    With the autonomous success probabilities ``X ~ Beta(*higher)`` (ranked first) and
    ``Y ~ Beta(*lower)`` (ranked next), the ranking is wrong when ``Y > X``:
    ``P(Err) = int f_Y(y) F_X(y) dy`` (Eq. 2.4's double integral of the two densities over the
    region where the order flips). Eq. 2.3 (the uncertainties span the gap between the two means)
    always holds for Beta distributions, whose supports overlap; Eq. 2.4 says how much it matters.

    Parameters
    ----------
    higher, lower : (float, float)
        The ``(alpha, beta)`` of the two Beta distributions, the higher-ranked one first.
    points : int, default 4001
        Grid points per piece: each distribution's mean +- 12 sd, and geometric grids towards 0
        and 1.

    Returns
    -------
    float
        ``P(Y > X)`` in [0, 1].

    Examples
    --------
    >>> from vaplan.planners import mislabel_probability
    >>> round(mislabel_probability((3.0, 1.0), (1.0, 1.0)), 4)   # P(U > X), X ~ Beta(3, 1): 1 / 4
    0.25
    """
    eps = 1e-12
    edge = np.geomspace(eps, 0.5, points)  # dense near 0 and 1, where a density with alpha < 1 peaks
    pieces = [edge, 1.0 - edge]
    for a, b in (higher, lower):
        mean = a / (a + b)
        sd = math.sqrt(a * b / ((a + b) ** 2 * (a + b + 1.0)))
        pieces.append(np.linspace(max(eps, mean - 12 * sd), min(1.0 - eps, mean + 12 * sd), points))
    x = np.unique(np.concatenate(pieces))
    dx = np.diff(x)

    def density(a: float, b: float) -> np.ndarray:
        log = (a - 1.0) * np.log(x) + (b - 1.0) * np.log1p(-x) + math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
        f = np.exp(log)
        return f / np.sum((f[1:] + f[:-1]) * dx / 2.0)

    fx, fy = density(*higher), density(*lower)
    Fx = np.concatenate([[0.0], np.cumsum((fx[1:] + fx[:-1]) * dx / 2.0)])
    g = fy * Fx
    return float(min(1.0, max(0.0, np.sum((g[1:] + g[:-1]) * dx / 2.0))))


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

