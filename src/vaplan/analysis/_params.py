"""Where each parameter key path of a task sits in its compiled arrays.

:class:`ParamIndex` mirrors the order in which :func:`vaplan.engine.compile_task` lays out modes,
groups and outcomes, so a value patched here gives exactly the arrays the core would compile from
``task.with_values(...)``. Group constants are recomputed with the core's formula and summation
order (Eq. 3.13-3.15 with the outcome costs folded in).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vaplan.engine import CompiledTask, compile_task
from vaplan.errors import PlanError
from vaplan.model import AUTONOMOUS, MANUAL, Task
from vaplan.model._task import missing_mass

__all__ = ["Param", "ParamIndex", "COST", "FAILURE", "OUT_COST", "OUT_P", "sampled_modes"]

COST, FAILURE, OUT_COST, OUT_P = "cost", "failure_cost", "outcome_cost", "p"


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter: ``kind`` in {cost, failure_cost, outcome_cost, p}; ``node`` its evaluation
    index; ``mode``/``group``/``outcome`` its compiled indices (-1 when not applicable)."""

    path: str
    kind: str
    node: int
    mode: int
    group: int
    outcome: int


class ParamIndex:
    """Path -> :class:`Param`, plus the outcome costs and failure costs the compiled arrays fold away."""

    def __init__(self, task: Task, compiled: CompiledTask | None = None, *, every_mode: bool = False):
        """``every_mode``: ``compiled`` lays out every mode of every node in the node's own order
        (:func:`vaplan.engine._modes.compile_modes`'s ``base``, a task with modes of its own)."""
        compiled = compiled or compile_task(task)
        self.compiled = compiled
        params: dict[str, Param] = {}
        out_cost = np.zeros(len(compiled.out_p), np.float64)  # 0 for the failure transitions (failure_to)
        group_fail: list[float] = []
        m_idx = 0
        for i, nid in enumerate(compiled.ids):
            node = task.nodes[nid]
            if node.kind == "goal":
                continue
            if every_mode:
                names = list(node.modes)
            elif node.switchable:
                names = [AUTONOMOUS, MANUAL]
            else:
                names = [next(iter(node.modes))]
            for name in names:
                mode = node.modes[name]
                base = f"nodes.{nid}.{name}"
                params[f"{base}.cost"] = Param(f"{base}.cost", COST, i, m_idx, -1, -1)
                for gi, g in enumerate(mode.groups):
                    gidx = int(compiled.mode_g0[m_idx]) + gi
                    gbase = f"{base}.groups[{gi}]" if mode.grouped else base
                    for oi, o in enumerate(g.outcomes):
                        oidx = int(compiled.group_o0[gidx]) + oi
                        params[f"{gbase}.next[{oi}].p"] = Param(f"{gbase}.next[{oi}].p", OUT_P, i, m_idx, gidx, oidx)
                        params[f"{gbase}.next[{oi}].cost"] = Param(f"{gbase}.next[{oi}].cost", OUT_COST, i, m_idx,
                                                                  gidx, oidx)
                        out_cost[oidx] = float(o.cost)
                    params[f"{gbase}.failure_cost"] = Param(f"{gbase}.failure_cost", FAILURE, i, m_idx, gidx, -1)
                    group_fail.append(float(g.failure_cost))
                m_idx += 1
        self.params = params
        self.out_cost = out_cost
        self.group_fail = np.asarray(group_fail, np.float64)
        # paths in the task's own order (Task.parameters), for reports
        self.order = [p for p, _ in task.parameters() if p in params]
        self.task = task

    def __getitem__(self, path: str) -> Param:
        try:
            return self.params[path]
        except KeyError:
            self.task._locate(path)  # raises the core's PlanError naming what is wrong
            raise PlanError(f"{path}: not a parameter of this task") from None

    def __contains__(self, path: str) -> bool:
        return path in self.params


def group_const(ct_group_o0: np.ndarray, out_p: np.ndarray, out_cost: np.ndarray, fail: float, g: int,
                fail_out: np.ndarray | None = None) -> float:
    """The core's group constant (same summation order as :func:`vaplan.engine.compile_task`).

    With ``fail_out`` (the compiled failure-transition index per group), a group that continues at
    ``failure_to`` has its failure transition's probability set to the new failure mass in ``out_p``.
    """
    psum = 0.0
    const = 0.0
    fo = -1 if fail_out is None else int(fail_out[g])
    for o in range(int(ct_group_o0[g]), int(ct_group_o0[g + 1])):
        if o == fo:
            continue
        p = float(out_p[o])
        psum += p
        const += p * float(out_cost[o])
    miss = missing_mass(psum)
    const += miss * fail
    if fo >= 0:
        out_p[fo] = miss
    return const


def predecessors(compiled: CompiledTask) -> tuple[np.ndarray, np.ndarray]:
    """CSR predecessor lists over every mode (an edge u -> v when some mode of u reaches v)."""
    n = compiled.n_nodes
    src: list[int] = []
    dst: list[int] = []
    for i in range(n):
        for m in {int(compiled.mode_auto[i]), int(compiled.mode_man[i])} - {-1}:
            for g in range(compiled.mode_g0[m], compiled.mode_g0[m + 1]):
                for o in range(compiled.group_o0[g], compiled.group_o0[g + 1]):
                    src.append(i)
                    dst.append(int(compiled.out_to[o]))
    src_a = np.asarray(src, np.int64)
    dst_a = np.asarray(dst, np.int64)
    order = np.argsort(dst_a, kind="stable")
    ptr = np.zeros(n + 1, np.int64)
    np.add.at(ptr, dst_a + 1, 1)
    return np.cumsum(ptr), src_a[order]


def sampled_modes(task: Task, ids):
    """``(node id, mode name, Mode)`` in the posterior sampler's column order: the nodes of ``ids``
    in that order (goals skipped), a switchable node's autonomous mode before its manual one."""
    for nid in ids:
        node = task.nodes[nid]
        if node.kind == "goal":
            continue
        for name in ([AUTONOMOUS, MANUAL] if node.switchable else [next(iter(node.modes))]):
            yield nid, name, node.modes[name]
