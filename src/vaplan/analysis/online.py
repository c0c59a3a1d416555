"""Online re-planning (thesis 5.1, 7.3.1): keep the VAP+ ladder and the exact optimum current while
probabilities and costs change, recomputing only what a change affects.

State kept between updates (N nodes, K switchable subtasks):

- ``E[L]``: the node values under the plan of level ``L`` (Alg. 3.1), ``L = 0..K``;
- ``S[row]``: for level ``L`` and each still-manual candidate ``c``, the node values under
  ``plan_L + {c}`` (Eq. 3.16-3.25 evaluates exactly these), and ``C[L, c]`` its E(start);
- the greedy order (which subtask level ``L+1`` switches);
- for the optimum, the per-node relaxation values (the Bellman pass of :func:`vaplan.optimum`).

A parameter of node ``v`` can only change the values of ``v`` and its ancestors ``D``. An update
recomputes ``D`` in every ``E[L]`` and ``S[row]`` (cost ``O(K^2 |D|)`` instead of the full ladder's
``O(K^2 |aff|)``) and re-takes each level's greedy choice from the refreshed ``C``. Where a choice
changes, the ladder above that level is rebuilt from scratch (its plans are new). Every value is
computed by the core's per-node formula on the same inputs, so the results are bit-for-bit those of
``vaplan.levels(task.with_values(...))`` and ``vaplan.optimum(...)``.

When a subtask labels several switchable nodes the optimum needs branch and bound; it is then
recomputed in full (by the core's method, on the patched arrays) when asked for, not incrementally.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping

import numpy as np

from vaplan.analysis._params import OUT_P, ParamIndex, check_value, group_const, predecessors
from vaplan.engine import CompiledTask, compile_task, evaluate_plan, kernel_args, ties
from vaplan.engine import kernels as AK
from vaplan.engine import kernels as K
from vaplan.errors import PlanError
from vaplan.model import Task
from vaplan.planners import (
    METHODS,
    Level,
    LevelsResult,
    OptimumResult,
    affected_sets,
    is_convex,
    ladder,
    optimal_level,
    optimum,
    repeated_subtasks,
)

__all__ = ["OnlinePlanner"]

#: Keep the candidate rows ``S`` (K(K+1)/2 x N floats) up to this many floats (~256 MB).
S_BUDGET = 32_000_000


class OnlinePlanner:
    """A planner whose ladder and optimum follow parameter updates incrementally.

    Parameters
    ----------
    task : Task
        The starting task; it is not modified (the planner works on its own arrays).
    keep_rows : bool, optional
        Keep the per-candidate value rows (faster updates, ``K(K+1)/2 * N`` floats). Default: when
        they fit in :data:`S_BUDGET`.

    Examples
    --------
    >>> import vaplan, pathlib
    >>> from vaplan.analysis import OnlinePlanner
    >>> task = vaplan.load_task(pathlib.Path(vaplan.__file__).parent / "examples" / "disinfection.yaml")
    >>> planner = OnlinePlanner(task)
    >>> planner.update({"nodes.track.autonomous.next[0].p": 0.2})
    >>> planner.levels() == vaplan.levels(task.with_values({"nodes.track.autonomous.next[0].p": 0.2}))
    True
    """

    def __init__(self, task: Task, *, keep_rows: bool | None = None):
        ct0 = compile_task(task)
        self._task0 = task
        self._index = ParamIndex(task, ct0)
        self._ct = dataclasses.replace(ct0, mode_cost=ct0.mode_cost.copy(), group_const=ct0.group_const.copy(),
                                       out_p=ct0.out_p.copy())
        self._out_cost = self._index.out_cost.copy()
        self._fail = self._index.group_fail.copy()
        self._overrides: dict[str, float] = {}
        self._task_cache: Task | None = task
        self._pred_ptr, self._pred_idx = predecessors(ct0)
        self._mark = np.zeros(ct0.n_nodes, np.int8)
        self._k = k = len(ct0.switchable)
        self._aff_ptr, self._aff_nodes = affected_sets(task, ct0)
        n = ct0.n_nodes
        rows = 1 + k * (k + 1) // 2
        self._keep_rows = (rows * n <= S_BUDGET) if keep_rows is None else bool(keep_rows)
        self._all_nodes = np.arange(n, dtype=np.int64)
        if self._keep_rows:
            self._ST = np.empty((n, rows))
            self._plan_T = np.zeros((max(k, 1), rows), np.int8)
            self._va, self._vm, self._gt = np.empty(rows), np.empty(rows), np.empty(rows)
        else:
            self._E = np.empty((k + 1, n))
            self._C = np.full((max(k, 1), max(k, 1)), np.inf)
            self._scratch = np.empty(n)
        self._costs = np.empty(k + 1)
        self._meta = None
        self._cyclic = bool(ct0.cyclic)
        self._subtasks = tuple(task.subtasks)
        self._fixed = dict(task.fixed_subtasks)
        self._order = np.zeros(k, np.int64)
        self._repeated = bool(repeated_subtasks(ct0))
        self._pending_ladder: set[int] = set()
        self._pending_opt: set[int] = set()
        self._levels: LevelsResult | None = None
        self._optimum: OptimumResult | None = None
        self._optimum_prev: OptimumResult | None = None
        self._sw_nodes = np.flatnonzero(ct0.switch >= 0)
        if self._cyclic:  # loops: each result from the planners on the patched arrays
            self.optimum_stats = {"skipped": 0, "bound": 0, "searched": 0}
            return
        self._build_ladder(0, full=True)
        self._relaxed_E = np.empty(n)
        self._choice = np.empty(n, np.int8)
        AK.relaxed_subset(*kernel_args(self._ct), np.arange(n, dtype=np.int64), self._relaxed_E, self._choice)
        # repeated subtasks: the last optimum (plan and its node values) warm-starts branch and bound
        self._reach_any = np.zeros(n, np.int8)
        K.reachable_any(ct0.mode_auto, ct0.mode_man, ct0.mode_g0, ct0.group_o0, ct0.out_to, ct0.start, self._reach_any)
        self._opt_plan: np.ndarray | None = None
        self._opt_E = np.empty(n)
        self.optimum_stats = {"skipped": 0, "bound": 0, "searched": 0}

    # -- state ---------------------------------------------------------------------------------
    @property
    def task(self) -> Task:
        """The current task (the starting task with every update applied)."""
        if self._task_cache is None:
            self._task_cache = self._task0.with_values(self._overrides)
        return self._task_cache

    @property
    def compiled(self) -> CompiledTask:
        """The current compiled arrays (equal to ``compile_task(self.task)``; do not modify)."""
        return self._ct

    def get(self, path: str) -> float:
        """The current value of the parameter at ``path``."""
        p = self._index[path]
        if p.kind == "cost":
            return float(self._ct.mode_cost[p.mode])
        if p.kind == "failure_cost":
            return float(self._fail[p.group])
        if p.kind == OUT_P:
            return float(self._ct.out_p[p.outcome])
        return float(self._out_cost[p.outcome])

    # -- updates -------------------------------------------------------------------------------
    def update(self, values: Mapping[str, float] | Iterable[tuple[str, float]]) -> None:
        """Change one or several parameters, by key path (``nodes.n3.autonomous.next[0].p``, ...).

        The same rules as :meth:`vaplan.model.Task.with_values` apply (a ``p`` in ``(0, 1]`` with its
        group summing to at most ``1 + 1e-9``, the failure mass absorbing the change; costs ``>= 0``);
        on a bad value a :class:`~vaplan.errors.PlanError` is raised and nothing changes.
        """
        items = list(values.items() if isinstance(values, Mapping) else values)
        if not items:
            return
        ct = self._ct
        # validate against a private copy of the touched outcome probabilities first (atomic)
        staged: list[tuple] = []
        p_view: dict[int, float] = {}
        for path, value in items:
            par = self._index[path]
            v = check_value(path, par.kind, value)
            if par.kind == OUT_P:
                p_view[par.outcome] = v
                g = par.group
                total = sum(p_view.get(o, float(ct.out_p[o])) for o in range(int(ct.group_o0[g]), int(ct.group_o0[g + 1]))
                            if o != ct.fail_out[g])
                if total > 1 + 1e-9:
                    raise PlanError(f"{path}: the group's probabilities would sum to more than 1")
            staged.append((path, par, v))
        touched_groups: set[int] = set()
        for path, par, v in staged:
            if par.kind == "cost":
                ct.mode_cost[par.mode] = v
            elif par.kind == "failure_cost":
                self._fail[par.group] = v
                touched_groups.add(par.group)
            elif par.kind == OUT_P:
                ct.out_p[par.outcome] = v
                touched_groups.add(par.group)
            else:
                self._out_cost[par.outcome] = v
                touched_groups.add(par.group)
            self._overrides[path] = v
            self._pending_ladder.add(par.node)
            self._pending_opt.add(par.node)
        for g in touched_groups:
            ct.group_const[g] = group_const(ct.group_o0, ct.out_p, self._out_cost, float(self._fail[g]), g,
                                            ct.fail_out)
        self._task_cache = None
        self._levels = None
        self._optimum = None

    # -- results -------------------------------------------------------------------------------
    def levels(self) -> LevelsResult:
        """The VAP+ ladder of the current task (equal to ``vaplan.levels(planner.task)``).

        On a graph with loops it is recomputed on the current arrays by :func:`vaplan.planners.ladder`
        (not incrementally)."""
        if self._levels is None and self._cyclic:
            self._pending_ladder.clear()
            self._levels = self._result(ladder(self._snapshot()))
        if self._levels is None:
            if self._pending_ladder:
                D = self._dirty(self._pending_ladder)
                self._pending_ladder.clear()
                self._refresh_ladder(D)
            self._levels = self._levels_result()
        return self._levels

    def optimum(self, method: str = "auto") -> OptimumResult:
        """The exact optimum of the current task (equal to ``vaplan.optimum(planner.task, method)``)."""
        if method != "auto":
            if method not in METHODS:
                raise PlanError(f"unknown optimum method {method!r}; choose from 'auto', {', '.join(map(repr, METHODS))}")
            return METHODS[method](self._snapshot())
        if self._optimum is None and self._cyclic:
            self._pending_opt.clear()
            self._optimum = optimum(self._snapshot())
        if self._optimum is None:
            if self._repeated:
                self._optimum = self._repeated_optimum()
            else:
                if self._pending_opt:
                    D = self._dirty(self._pending_opt)
                    self._pending_opt.clear()
                    AK.relaxed_subset(*kernel_args(self._ct), D, self._relaxed_E, self._choice)
                ct = self._ct
                plan = np.zeros(self._k, np.int8)
                plan[ct.switch[self._sw_nodes]] = self._choice[self._sw_nodes]
                auto = tuple(s for s, on in zip(ct.switchable, plan, strict=True) if on)
                self._optimum = OptimumResult(auto, float(self._relaxed_E[ct.start]), "bellman", 1,
                                              float(evaluate_plan(ct, plan)[1][ct.start]))
        return self._optimum

    # -- internals -----------------------------------------------------------------------------
    def _repeated_optimum(self) -> OptimumResult:
        """Branch and bound, incrementally: skip it when the change cannot matter, else warm-start it.

        1. no previous optimum: a full run (:func:`vaplan.planners.optimum`, branch and bound);
        2. every changed node unreachable from the start under every plan: E(start) of every plan is
           unchanged, so the previous result stands;
        3. otherwise the previous optimal plan is re-evaluated over the dirty nodes ``D`` and the
           per-node relaxation (a lower bound over all plans) is refreshed over ``D``; when the plan's
           cost ties or is below the bound it is still optimal;
        4. else branch and bound runs with that plan as the incumbent.
        """
        ct = self._ct
        args = kernel_args(ct)
        pending = self._pending_opt
        prev = self._optimum_prev if self._opt_plan is not None else None
        if prev is not None and pending and not any(self._reach_any[v] for v in pending):
            self._pending_opt.clear()
            self.optimum_stats["skipped"] += 1
            return prev
        if pending:
            D = self._dirty(pending)
            pending.clear()
            AK.relaxed_subset(*args, D, self._relaxed_E, self._choice)
            if self._opt_plan is not None:
                K.evaluate_subset(*args, self._opt_plan, D, self._opt_E)
        if prev is not None:
            c, lb = float(self._opt_E[ct.start]), float(self._relaxed_E[ct.start])
            if c <= lb or ties(c, lb):
                self.optimum_stats["bound"] += 1
                auto = tuple(s for s, on in zip(ct.switchable, self._opt_plan, strict=True) if on)
                res = OptimumResult(auto, c, "branch_and_bound", 1,
                                    float(evaluate_plan(ct, self._opt_plan)[1][ct.start]))
                self._optimum_prev = res
                return res
        res = optimum(self._snapshot(), "branch_and_bound", incumbent=self._opt_plan)
        self.optimum_stats["searched"] += 1
        self._opt_plan = ct.plan_vector(res.autonomous)
        K.evaluate(*args, self._opt_plan, self._opt_E)
        self._optimum_prev = res
        return res

    def _snapshot(self) -> CompiledTask:
        ct = self._ct
        return dataclasses.replace(ct, mode_cost=ct.mode_cost.copy(), group_const=ct.group_const.copy(),
                                   out_p=ct.out_p.copy())

    def _dirty(self, nodes: set[int]) -> np.ndarray:
        seeds = np.fromiter(nodes, np.int64, len(nodes))
        return AK.ancestors(self._pred_ptr, self._pred_idx, seeds, self._mark)

    def _build_ladder(self, L0: int, *, full: bool = False) -> None:
        args = kernel_args(self._ct)
        if self._keep_rows:
            AK.ladder_rows_build(*args, L0, self._order, self._ST, self._plan_T, self._all_nodes, self._ct.start,
                                 self._va, self._vm, self._gt)
            return
        if full:
            K.evaluate(*args, np.zeros(self._k, np.int8), self._E[0])
        if self._k:
            AK.ladder_build_lean(*args, L0, self._order, self._E, self._aff_ptr, self._aff_nodes, self._ct.start,
                                 self._C, self._scratch)

    def _refresh_ladder(self, D: np.ndarray) -> None:
        args = kernel_args(self._ct)
        if self._keep_rows:
            AK.ladder_rows_update(*args, self._order, self._ST, self._plan_T, D, self._all_nodes, self._ct.start,
                                  self._va, self._vm, self._gt)
            return
        if self._k == 0:
            K.evaluate_subset(*args, np.zeros(0, np.int8), D, self._E[0])
            return
        changed = AK.ladder_update_lean(*args, self._order, self._E, D, self._aff_ptr, self._aff_nodes,
                                        self._ct.start, self._C, self._scratch)
        if changed < self._k:
            # level `changed` is current (E and candidates); its choice and everything above is new
            self._build_ladder(changed)

    def _level_costs(self) -> list[float]:
        if self._keep_rows:
            AK.ladder_rows_costs(self._ST, self._order, self._ct.start, self._costs)
            return self._costs.tolist()
        return self._E[:, self._ct.start].tolist()

    def _levels_result(self) -> LevelsResult:
        ct = self._ct
        k = self._k
        costs = self._level_costs()
        key = self._order.tobytes()
        if self._meta is None or self._meta[0] != key:
            plan = np.zeros(k, np.int8)
            meta = [(None, ())]
            for L in range(k):
                s = int(self._order[L])
                plan[s] = 1
                meta.append((ct.switchable[s], tuple(ct.switchable[i] for i in range(k) if plan[i])))
            self._meta = (key, meta)
        levels = []
        plan = np.zeros(k, np.int8)
        for L, ((sw, auto), c) in enumerate(zip(self._meta[1], costs, strict=True)):
            if L:
                plan[int(self._order[L - 1])] = 1
            levels.append(Level(L, sw, auto, c, float(evaluate_plan(ct, plan)[1][ct.start])))
        return self._result(levels)

    def _result(self, levels) -> LevelsResult:
        task = self._task0
        costs = [lv.expected_cost for lv in levels]
        return LevelsResult(
            task=task.name,
            units=task.units,
            subtasks=self._subtasks,
            fixed=dict(self._fixed),
            levels=tuple(levels),
            optimal_level=optimal_level(costs),
            convex=is_convex(costs),
        )
