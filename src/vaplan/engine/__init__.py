"""Expected-cost engine: E(start) of a plan (thesis Eq. 3.8, 3.9, 3.11, 3.13-3.15)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from vaplan.engine import _kernels as K
from vaplan.engine._compiled import CompiledTask, compile_task
from vaplan.errors import PlanError
from vaplan.model import Task

__all__ = ["CostResult", "expected_cost", "compile_task", "CompiledTask", "plan_vector", "evaluate_vector", "ties"]

REL_TIE = 1e-9


def ties(a: float, b: float) -> bool:
    """Two costs tie when ``|a - b| <= 1e-9 * max(|a|, |b|)``."""
    return abs(a - b) <= REL_TIE * max(abs(a), abs(b))


def kernel_args(ct: CompiledTask) -> tuple:
    return (ct.mode_auto, ct.mode_man, ct.switch, ct.mode_cost, ct.mode_g0, ct.group_const,
            ct.group_o0, ct.out_to, ct.out_p)


def plan_vector(task: Task, autonomous: Iterable[str]) -> np.ndarray:
    """The plan as a 0/1 vector over ``task.switchable``; unknown subtasks are an error, declared
    but non-switchable ones change nothing."""
    autonomous = list(autonomous)
    unknown = [s for s in autonomous if s not in task.subtasks]
    if unknown:
        raise PlanError(f"unknown subtask {unknown[0]!r} (declared: {', '.join(task.subtasks)})")
    return compile_task(task).plan_vector(autonomous)


def evaluate_vector(task: Task, plan: np.ndarray) -> np.ndarray:
    """E at every node (evaluation order) for a 0/1 plan vector over ``task.switchable``."""
    ct = compile_task(task)
    E = np.empty(ct.n_nodes)
    K.evaluate(*kernel_args(ct), np.ascontiguousarray(plan, dtype=np.int8), E)
    return E


@dataclass(frozen=True)
class CostResult:
    """The expected cost of one plan: ``expected_cost`` = E(start), ``values`` per node."""

    autonomous: tuple[str, ...]
    expected_cost: float
    values: np.ndarray = field(repr=False)
    _ids: tuple[str, ...] = field(repr=False, default=())
    _order: tuple[str, ...] = field(repr=False, default=())

    @property
    def nodes(self) -> Mapping[str, float]:
        """Node id -> E(node), in the task's node declaration order."""
        pos = {nid: i for i, nid in enumerate(self._ids)}
        return {nid: float(self.values[pos[nid]]) for nid in self._order}

    def to_dict(self) -> dict:
        return {"expected_cost": self.expected_cost, "nodes": dict(self.nodes)}


def expected_cost(task: Task, autonomous: Iterable[str] = ()) -> CostResult:
    """Expected cost of the plan that runs ``autonomous`` subtasks autonomously, the rest manually.

    Parameters
    ----------
    task : Task
    autonomous : iterable of str
        Subtask ids to run autonomously. Other switchable subtasks run manually; naming a
        non-switchable subtask changes nothing; an undeclared subtask is a :class:`PlanError`.

    Examples
    --------
    >>> import vaplan
    >>> t = vaplan.loads_task('''
    ... name: one step
    ... start: a
    ... subtasks: {P1: pick}
    ... nodes:
    ...   a: {subtask: P1, autonomous: {cost: 2, next: [{to: g, p: 0.5}], failure_cost: 10},
    ...       manual: {cost: 6, next: [{to: g, p: 1}]}}
    ...   g: {goal: true}
    ... ''')
    >>> vaplan.expected_cost(t, autonomous=["P1"]).expected_cost
    7.0
    """
    ct = compile_task(task)
    vec = plan_vector(task, autonomous)
    E = evaluate_vector(task, vec)
    auto = tuple(s for s, on in zip(ct.switchable, vec, strict=True) if on)
    return CostResult(auto, float(E[ct.start]), E, ct.ids, tuple(task.nodes))
