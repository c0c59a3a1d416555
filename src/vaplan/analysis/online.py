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

Loops. When the only loops are restarts to the start and retries in place, every subtask labels one
switchable node and every mode has one group, the ladder is kept on the graph cut at the start
(:func:`vaplan.engine.kernels.restart_cut`, probability-0 outcomes kept so the layout survives
updates): per level ``L`` the node values ``a`` (the restart node worth 0), the restart
probabilities ``b`` and the reach probabilities ``d`` under ``plan_L``. E(start) is affine in
``x = E(start)``, so a plan costs ``a / (1 - b)``; each candidate (switchable node ``w``) is scored by
the performance-difference identity ``a' = a + d(w) (a_auto(w) - a(w))``, ``b'`` likewise (what the
batch ladder's scorer computes for such candidates). An update recomputes ``a`` (and, if a ``p``
changed, ``b`` and ``d``) at the changed nodes' ancestors on the cut graph in every level; choices
and the rebuild above a changed one are as without loops. The results are those of
``vaplan.levels`` up to rounding (same greedy order; costs and success probabilities to ~1e-12
relative), not bit for bit; a level within :data:`~vaplan.engine.kernels.CUT_MARGIN` of never
finishing takes its cost and success probability from the loop solver. Other loops, repeated subtasks on such graphs and a group
that only retries itself recompute the ladder on the patched arrays (:func:`vaplan.planners.ladder`);
``optimum()`` on any graph with loops is recomputed by :func:`vaplan.optimum`.

Several modes. On a task with modes of its own every mode of every node is laid out once
(:func:`vaplan.engine._modes.compile_modes`) and an update patches those arrays; ``levels()`` and
``optimum()`` are the generalised ladder and the optimum over the product of the modes on them
(:func:`vaplan.planners.modes.ladder_of`, :func:`~vaplan.planners.modes.optimum_of`), recomputed
when asked after an update (not incrementally), bit for bit those of the updated task.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

import numpy as np

from vaplan.analysis._params import OUT_P, ParamIndex, group_const, predecessors
from vaplan.engine import REL_TIE, CompiledTask, compile_task, evaluate_plan, ties
from vaplan.engine import kernels as K
from vaplan.engine.kernels import CUT_MARGIN
from vaplan.errors import PlanError
from vaplan.model import AUTONOMOUS, MANUAL, Task, check_parameter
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

if TYPE_CHECKING:
    from vaplan.engine._modes import ModesCompiled

__all__ = ["OnlinePlanner"]

#: Keep the candidate rows ``S`` (K(K+1)/2 x N floats) up to this many floats (~256 MB).
S_BUDGET = 32_000_000

#: A planner on a task of at least this many nodes runs its kernels compiled from the start (an
#: update runs several; as Python they cost milliseconds each at 1,000 nodes, compiled microseconds,
#: and loading them from Numba's cache is paid once).
COMPILED_NODES = 200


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
        self._modes: ModesCompiled | None = None
        if task.multimode:
            self._init_modes(task)
            return
        ct0 = compile_task(task)
        if ct0.n_nodes >= COMPILED_NODES:
            K.prefer_compiled(K)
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
        # the greedy order's bytes (None: no order yet) and, per level, (the subtask it switches, the
        # autonomous subtasks)
        self._meta: tuple[bytes | None, list[tuple[str | None, tuple[str, ...]]]] = (None, [])
        self._meta_modes: tuple[object, list[Mapping[str, str]]] | None = None  # each level's modes, per _meta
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
        self._pending_p = False
        # restarts and retries in place: the ladder on the cut graph; other loops: each result from
        # the planners on the patched arrays
        self._restart = _RestartLadder.build(self._ct) if self._cyclic else None
        # per-level E and P rows for the levels' P(goal), when they fit (else each level in full)
        self._succ: tuple[np.ndarray, np.ndarray] | None = None
        self._succ_order = np.zeros(k, np.int64)
        self._succ_nodes: np.ndarray | None = None if 2 * (k + 1) * n > S_BUDGET else np.zeros(0, np.int64)
        if self._cyclic:
            self.optimum_stats = {"skipped": 0, "bound": 0, "searched": 0}
            return
        self._build_ladder(0, full=True)
        self._relaxed_E = np.empty(n)
        self._choice = np.empty(n, np.int8)
        K.relaxed_subset(self._ct.arrays, np.arange(n, dtype=np.int64), self._relaxed_E, self._choice)
        # repeated subtasks: the last optimum (plan and its node values) warm-starts branch and bound
        self._reach_any = np.zeros(n, np.int8)
        K.reachable_any(ct0.mode_auto, ct0.mode_man, ct0.mode_g0, ct0.group_o0, ct0.out_to, ct0.start, self._reach_any)
        self._opt_plan: np.ndarray | None = None
        self._opt_E = np.empty(n)
        self.optimum_stats = {"skipped": 0, "bound": 0, "searched": 0}

    def _init_modes(self, task: Task) -> None:
        """A task with modes of its own: every mode of every node laid out once
        (:func:`~vaplan.engine._modes.compile_modes`), patched in place by :meth:`update`; each result
        is the generalised ladder or optimum on the patched arrays (module docstring)."""
        from vaplan.engine._modes import compile_modes

        mc = compile_modes(task)
        if mc.base.n_nodes >= COMPILED_NODES:
            K.prefer_compiled(K)
        self._task0 = task
        self._modes = mc
        self._index = ParamIndex(task, mc.base, every_mode=True)
        self._ct = dataclasses.replace(mc.base, mode_cost=mc.base.mode_cost.copy(),
                                       group_const=mc.base.group_const.copy(), out_p=mc.base.out_p.copy())
        self._out_cost = self._index.out_cost.copy()
        self._fail = self._index.group_fail.copy()
        self._overrides = {}
        self._task_cache = task
        self._k = mc.k
        self._cyclic = bool(mc.base.cyclic)
        self._pending_ladder = set()
        self._pending_opt = set()
        self._pending_p = False
        self._levels = None
        self._optimum = None
        self.optimum_stats = {"skipped": 0, "bound": 0, "searched": 0}

    def _modes_now(self):
        """The task's modes with the current numbers (the patched arrays, copied)."""
        mc = self._modes
        now = dataclasses.replace(mc, base=self._snapshot())
        if self._cyclic:  # the loop structure is the graph's alone
            now.__dict__["loops"] = mc.loops
        return now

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
        compiled = self._ct
        # validate against a private copy of the touched outcome probabilities first (atomic)
        staged: list[tuple] = []
        p_view: dict[int, float] = {}
        for path, value in items:
            par = self._index[path]
            v = check_parameter(path, par.kind, value)
            if par.kind == OUT_P:
                p_view[par.outcome] = v
                g = par.group
                total = sum(p_view.get(o, float(compiled.out_p[o])) for o in range(int(compiled.group_o0[g]), int(compiled.group_o0[g + 1]))
                            if o != compiled.fail_out[g])
                if total > 1 + 1e-9:
                    raise PlanError(f"{path}: the group's probabilities would sum to more than 1")
            staged.append((path, par, v))
        touched_groups: set[int] = set()
        for path, par, v in staged:
            if par.kind == "cost":
                compiled.mode_cost[par.mode] = v
            elif par.kind == "failure_cost":
                self._fail[par.group] = v
                touched_groups.add(par.group)
            elif par.kind == OUT_P:
                compiled.out_p[par.outcome] = v
                touched_groups.add(par.group)
                self._pending_p = True
            else:
                self._out_cost[par.outcome] = v
                touched_groups.add(par.group)
            self._overrides[path] = v
            self._pending_ladder.add(par.node)
            self._pending_opt.add(par.node)
        for g in touched_groups:
            compiled.group_const[g] = group_const(compiled.group_o0, compiled.out_p, self._out_cost, float(self._fail[g]), g,
                                            compiled.fail_out)
        self._task_cache = None
        self._levels = None
        self._optimum = None

    # -- results -------------------------------------------------------------------------------
    def levels(self) -> LevelsResult:
        """The VAP+ ladder of the current task (equal to ``vaplan.levels(planner.task)``).

        On a graph whose loops are restarts and retries in place it is kept on the cut graph (equal up
        to rounding, see the module docstring); on other loops it is recomputed on the current arrays
        by :func:`vaplan.planners.ladder`. On a task with modes of its own it is the generalised
        ladder on the current arrays (:func:`vaplan.planners.modes.ladder_of`)."""
        if self._modes is not None:
            if self._levels is None:
                from vaplan.planners.modes import ladder_of
                from vaplan.planners.vapplus import _result

                self._pending_ladder.clear()
                self._levels = _result(self._task0, ladder_of(self._task0, self._modes_now()))
            return self._levels
        if self._levels is None and self._cyclic:
            rl = self._restart
            if rl is not None and rl.refresh(self._pending_ladder, self._pending_p):
                costs, success = rl.results()
                self._levels = self._ladder_levels(rl.order, costs, success)
            else:
                self._levels = self._result(ladder(self._snapshot()))
            self._pending_ladder.clear()
            self._pending_p = False
        if self._levels is None:
            if self._pending_ladder:
                D = self._dirty(self._pending_ladder)
                self._pending_ladder.clear()
                self._refresh_ladder(D)
                if self._succ_nodes is not None:  # the success rows are current but at D
                    self._succ_nodes = D if not self._succ_nodes.size else np.union1d(self._succ_nodes, D)
            self._levels = self._levels_result()
        if self._levels.levels and not self._levels.levels[0].modes and self._k:
            from vaplan.planners.vapplus import _with_modes

            self._levels = dataclasses.replace(self._levels, levels=tuple(_with_modes(self._task0,
                                                                                      list(self._levels.levels))))
        return self._levels

    def _with_modes(self, res: OptimumResult) -> OptimumResult:
        """``res`` with its plan as modes (``autonomous``/``manual`` per switchable subtask), as
        :func:`vaplan.optimum` reports it."""
        if res.modes or not self._k:
            return res
        auto = set(res.autonomous)
        return dataclasses.replace(res, modes={s: "autonomous" if s in auto else "manual" for s in self._ct.switchable})

    def optimum(self, method: str = "auto") -> OptimumResult:
        """The exact optimum of the current task (equal to ``vaplan.optimum(planner.task, method)``)."""
        if self._modes is not None:
            if method != "auto" or self._optimum is None:
                from vaplan.planners.modes import optimum_of

                got = optimum_of(self._task0, self._modes_now(), method)
                res = OptimumResult(got["autonomous"], got["expected_cost"], got["method"], got["nodes_explored"],
                                    got["success_probability"], modes=got["modes"])
                if method != "auto":
                    return res
                self._pending_opt.clear()
                self._optimum = res
            return self._optimum
        if method != "auto":
            if method not in METHODS:
                raise PlanError(f"unknown optimum method {method!r}; choose from 'auto', {', '.join(map(repr, METHODS))}")
            return self._with_modes(METHODS[method](self._snapshot()))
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
                    K.relaxed_subset(self._ct.arrays, D, self._relaxed_E, self._choice)
                compiled = self._ct
                plan = np.zeros(self._k, np.int8)
                plan[compiled.switch[self._sw_nodes]] = self._choice[self._sw_nodes]
                auto = tuple(s for s, on in zip(compiled.switchable, plan, strict=True) if on)
                self._optimum = OptimumResult(auto, float(self._relaxed_E[compiled.start]), "bellman", 1,
                                              float(evaluate_plan(compiled, plan)[1][compiled.start]))
        self._optimum = self._with_modes(self._optimum)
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
        compiled = self._ct
        args = compiled.arrays
        pending = self._pending_opt
        prev = self._optimum_prev if self._opt_plan is not None else None
        if prev is not None and pending and not any(self._reach_any[v] for v in pending):
            self._pending_opt.clear()
            self.optimum_stats["skipped"] += 1
            return prev
        if pending:
            D = self._dirty(pending)
            pending.clear()
            K.relaxed_subset(args, D, self._relaxed_E, self._choice)
            if self._opt_plan is not None:
                K.evaluate_subset(args, self._opt_plan, D, self._opt_E)
        if prev is not None and (plan := self._opt_plan) is not None:
            c, lb = float(self._opt_E[compiled.start]), float(self._relaxed_E[compiled.start])
            if c <= lb or ties(c, lb):
                self.optimum_stats["bound"] += 1
                auto = tuple(s for s, on in zip(compiled.switchable, plan, strict=True) if on)
                res = OptimumResult(auto, c, "branch_and_bound", 1,
                                    float(evaluate_plan(compiled, plan)[1][compiled.start]))
                self._optimum_prev = res
                return res
        res = optimum(self._snapshot(), "branch_and_bound", incumbent=self._opt_plan)
        self.optimum_stats["searched"] += 1
        self._opt_plan = compiled.plan_vector(res.autonomous)
        K.evaluate(args, self._opt_plan, self._opt_E)
        self._optimum_prev = res
        return res

    def _snapshot(self) -> CompiledTask:
        compiled = self._ct
        return dataclasses.replace(compiled, mode_cost=compiled.mode_cost.copy(), group_const=compiled.group_const.copy(),
                                   out_p=compiled.out_p.copy())

    def _dirty(self, nodes: set[int]) -> np.ndarray:
        seeds = np.fromiter(nodes, np.int64, len(nodes))
        return K.ancestors(self._pred_ptr, self._pred_idx, seeds, self._mark)

    def _build_ladder(self, L0: int, *, full: bool = False) -> None:
        args = self._ct.arrays
        if self._keep_rows:
            K.ladder_rows_build(args, L0, self._order, self._ST, self._plan_T, self._all_nodes, self._ct.start,
                                 self._va, self._vm, self._gt)
            return
        if full:
            K.evaluate(args, np.zeros(self._k, np.int8), self._E[0])
        if self._k:
            K.ladder_build_lean(args, L0, self._order, self._E, self._aff_ptr, self._aff_nodes, self._ct.start,
                                 self._C, self._scratch)

    def _refresh_ladder(self, D: np.ndarray) -> None:
        args = self._ct.arrays
        if self._keep_rows:
            K.ladder_rows_update(args, self._order, self._ST, self._plan_T, D, self._all_nodes, self._ct.start,
                                  self._va, self._vm, self._gt)
            return
        if self._k == 0:
            K.evaluate_subset(args, np.zeros(0, np.int8), D, self._E[0])
            return
        changed = K.ladder_update_lean(args, self._order, self._E, D, self._aff_ptr, self._aff_nodes,
                                        self._ct.start, self._C, self._scratch)
        if changed < self._k:
            # level `changed` is current (E and candidates); its choice and everything above is new
            self._build_ladder(changed)

    def _level_costs(self) -> list[float]:
        if self._keep_rows:
            K.ladder_rows_costs(self._ST, self._order, self._ct.start, self._costs)
            return self._costs.tolist()
        return self._E[:, self._ct.start].tolist()

    def _levels_result(self) -> LevelsResult:
        return self._ladder_levels(self._order, self._level_costs(), None)

    def _ladder_levels(self, order: np.ndarray, costs: list[float], success: list[float] | None) -> LevelsResult:
        """The levels of the greedy ``order`` with their costs; ``success`` (per level) when known,
        else each level's plan is evaluated for it."""
        compiled = self._ct
        k = self._k
        key = order.tobytes()
        if self._meta[0] != key:
            plan = np.zeros(k, np.int8)
            meta: list[tuple[str | None, tuple[str, ...]]] = [(None, ())]
            for L in range(k):
                s = int(order[L])
                plan[s] = 1
                meta.append((compiled.switchable[s], tuple(compiled.switchable[i] for i in range(k) if plan[i])))
            self._meta = (key, meta)
        if success is None and (self._cyclic or self._succ_nodes is None):
            success = []
            plan = np.zeros(k, np.int8)
            for L in range(k + 1):
                if L:
                    plan[int(order[L - 1])] = 1
                success.append(float(evaluate_plan(compiled, plan)[1][compiled.start]))
        elif success is None:
            success = self._ladder_success(order)
        if self._meta_modes is None or self._meta_modes[0] is not self._meta:
            switchable = self._task0.switchable
            self._meta_modes = (self._meta, [
                {s: AUTONOMOUS if s in set(auto) else MANUAL for s in switchable}
                for _sw, auto in self._meta[1]])
        modes = self._meta_modes[1]
        return self._result([Level(L, sw, auto, c, p, modes=modes[L], mode=None if sw is None else AUTONOMOUS)
                             for L, ((sw, auto), c, p) in enumerate(zip(self._meta[1], costs, success, strict=True))])

    def _ladder_success(self, order: np.ndarray) -> list[float]:
        """Each level's P(goal) from rows kept per level: recomputed at the nodes changed since the last
        call (their ancestors included) where the level's plan is the same, in full where it is new."""
        compiled = self._ct
        k, n = self._k, compiled.n_nodes
        order = np.ascontiguousarray(order, np.int64)
        if self._succ is None:
            self._succ = (np.empty((k + 1, n)), np.empty((k + 1, n)))
            first = 0
        else:
            diff = np.flatnonzero(order != self._succ_order)
            first = int(diff[0]) + 1 if diff.size else k + 1
        out = np.empty(k + 1)
        K.ladder_success(compiled.arrays, order, compiled.start, self._succ_nodes, first, self._succ[0], self._succ[1], out)
        self._succ_order = order.copy()
        self._succ_nodes = np.zeros(0, np.int64)
        return out.tolist()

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


class _RestartLadder:
    """The ladder of a graph whose only loops are restarts to the start and retries in place, kept on
    the graph cut at the start (see the module docstring; ``compiled`` is the planner's patched arrays).

    Columns ``L = 0..K`` of ``V`` (node values, restart node 0 worth 0) and ``R`` (probability of
    reaching the restart node) and rows of ``d`` (reach probabilities from the start) belong to
    ``plan_L``, the first ``L`` subtasks of ``order`` autonomous. The cut graph gets one extra node per
    subtask after all others, running that subtask's autonomous mode (its switchable node's
    successors, nobody's successor): its values are the autonomous mode's value at the switchable
    node under each plan, which the candidates' scores need.
    """

    @classmethod
    def build(cls, compiled: CompiledTask) -> _RestartLadder | None:
        """The state for ``compiled``, or ``None`` when its loops, groups or subtasks do not allow it."""
        layout = K.restart_layout(compiled, drop_zero=False)
        if layout is None:
            return None
        counts = np.bincount(compiled.switch[compiled.switch >= 0], minlength=len(compiled.switchable))
        if (counts != 1).any():
            return None
        cut = K.restart_cut(compiled, drop_zero=False)
        return None if cut is None else cls(compiled, cut, layout)

    def __init__(self, compiled: CompiledTask, cut: CompiledTask, layout: tuple):
        owner, retry, keep = layout
        self.k = k = len(compiled.switchable)
        n0 = cut.n_nodes
        # each subtask's switchable node (cut index), and its autonomous stand-in at n0 + subtask
        self.w = np.argsort(np.where(cut.switch >= 0, cut.switch, k), kind="stable")[:k]
        self.shadow = np.arange(n0, n0 + k)
        self.x = slice(n0, n0 + k)  # the stand-ins' rows
        auto = cut.mode_auto[self.w]
        cut = dataclasses.replace(
            cut, ids=cut.ids + tuple(f"<autonomous {s}>" for s in cut.switchable),
            mode_auto=np.append(cut.mode_auto, auto), mode_man=np.append(cut.mode_man, auto),
            switch=np.append(cut.switch, np.full(k, -1, np.int64)))
        self.compiled, self.cut = compiled, cut
        n = cut.n_nodes
        self.args = cut.arrays
        # the restart probability: no costs, the restart node worth 1 (its row is set below)
        self.args_r = self.args._replace(mode_cost=np.zeros_like(cut.mode_cost),
                                         group_const=np.zeros_like(cut.group_const))
        self.pred_ptr, self.pred_idx = predecessors(cut)
        self.mark = np.zeros(n, np.int8)
        self.nodes = np.arange(1, n, dtype=np.int64)  # all but the restart node, whose values are fixed
        self.shadow_of = dict(zip((self.w - 1).tolist(), self.shadow.tolist(), strict=True))
        # per group of compiled: its mode, retry outcomes and kept outcomes (compiled index, cut index)
        pos = np.full(len(owner), -1, np.int64)
        pos[keep] = np.arange(int(keep.sum()))
        self.g_mode = np.repeat(np.arange(len(compiled.mode_cost)), np.diff(compiled.mode_g0)).tolist()
        o0 = compiled.group_o0.tolist()
        retry_l, pos_l = retry.tolist(), pos.tolist()
        self.g_retry = [[o for o in range(o0[g], o0[g + 1]) if retry_l[o]] for g in range(len(o0) - 1)]
        self.g_keep = [[(o, pos_l[o]) for o in range(o0[g], o0[g + 1]) if pos_l[o] >= 0] for g in range(len(o0) - 1)]
        self.only_retry: set[int] = set()
        self.order = np.zeros(k, np.int64)
        self.plans = np.zeros((k + 1, k), np.int8)
        self.plan_T = np.zeros((k, k + 1), np.int8)
        self.V = np.zeros((n, k + 1))
        self.R = np.zeros((n, k + 1))
        self.R[0] = 1.0
        self.d = np.zeros((k + 1, n))
        self.va, self.vm, self.gt = np.empty(k + 1), np.empty(k + 1), np.empty(k + 1)
        self.goals = np.flatnonzero(cut.mode_man < 0)
        self.used: tuple[bytes, np.ndarray] = (b"", np.zeros((k, k), bool))
        self.stale = True

    def _patch(self, nodes: set[int]) -> None:
        """The cut's values at ``nodes`` (of ``compiled``) from ``compiled``'s: :func:`vaplan.engine.kernels.restart_values`, group by group."""
        compiled, cut = self.compiled, self.cut
        mc, gc, p = compiled.mode_cost, compiled.group_const, compiled.out_p
        for v in nodes:
            for m in {int(compiled.mode_auto[v]), int(compiled.mode_man[v])} - {-1}:
                cut.mode_cost[m] = mc[m]
                for g in range(int(compiled.mode_g0[m]), int(compiled.mode_g0[m + 1])):
                    s = 0.0
                    for o in self.g_retry[g]:
                        s += float(p[o])
                    if s >= 1.0:
                        self.only_retry.add(g)
                        continue
                    self.only_retry.discard(g)
                    scale = 1.0 / (1.0 - s)
                    mu = float(mc[self.g_mode[g]])
                    cut.group_const[g] = (mu + float(gc[g])) * scale - mu if s > 0 else gc[g]
                    for o, j in self.g_keep[g]:
                        cut.out_p[j] = float(p[o]) * scale

    def refresh(self, seeds: set[int], p_changed: bool) -> bool:
        """Bring the state up to date after changes at the nodes ``seeds`` (of ``compiled``); ``False`` when
        a group only retries itself (no cut: the caller recomputes, and the state is rebuilt once the
        cut exists again)."""
        self._patch(seeds)
        if self.only_retry:
            self.stale = True
            return False
        if self.stale:
            self.stale = False
            self._choose(rebuild=True)
            return True
        if seeds:
            cut_seeds = [v + 1 for v in seeds] + [self.shadow_of[v] for v in seeds if v in self.shadow_of]
            D = K.ancestors(self.pred_ptr, self.pred_idx, np.asarray(cut_seeds, np.int64), self.mark)
            cols = self.k + 1
            K.eval_rows(self.args, self.V, D, 0, cols, self.plan_T, self.va, self.vm, self.gt)
            if p_changed:
                K.eval_rows(self.args_r, self.R, D, 0, cols, self.plan_T, self.va, self.vm, self.gt)
                for L in range(cols):
                    self._reach(L)
        self._choose(rebuild=False)
        return True

    def results(self) -> tuple[list[float], list[float]]:
        """E(start) and P(reach a goal) of every level."""
        s = self.cut.start
        a, b = self.V[s], self.R[s]
        g = self.d[:, self.goals].sum(axis=1)
        costs, success = [], []
        for L, (aL, bL, gL) in enumerate(zip(a.tolist(), b.tolist(), g.tolist(), strict=True)):
            if 1.0 - bL >= CUT_MARGIN:
                costs.append(aL / (1.0 - bL))
                success.append(gL / (1.0 - bL))
            else:  # (nearly) never finishes: the loop solver decides, exactly
                E, P = evaluate_plan(self.compiled, self.plans[L])
                costs.append(float(E[self.compiled.start]))
                success.append(float(P[self.compiled.start]))
        return costs, success

    def _reach(self, L: int) -> None:
        cut = self.cut
        K.visit_probabilities(cut.mode_auto, cut.mode_man, cut.switch, cut.mode_g0, cut.group_o0, cut.out_to,
                              cut.out_p, self.plans[L], cut.start, self.d[L])

    def _column(self, L: int) -> None:
        """Level ``L``'s plan from ``order[:L]`` and its values over every node."""
        plan = self.plans[L]
        plan[:] = 0
        plan[self.order[:L]] = 1
        self.plan_T[:, L] = plan
        K.eval_rows(self.args, self.V, self.nodes, L, L + 1, self.plan_T, self.va, self.vm, self.gt)
        K.eval_rows(self.args_r, self.R, self.nodes, L, L + 1, self.plan_T, self.va, self.vm, self.gt)
        self._reach(L)

    def _scores(self, l0: int, l1: int) -> np.ndarray:
        """``E(start)`` of ``plan_L + {c}`` for every level ``l0 <= L < l1`` (rows) and subtask ``c``
        (columns), by the performance-difference identity (exact here: single groups, no loops)."""
        s, w, x = self.cut.start, self.w, self.x
        V, R = self.V[:, l0:l1], self.R[:, l0:l1]
        dw = self.d[l0:l1][:, w]
        a = V[s][:, None] + dw * (V[x] - V[w]).T
        rest = 1.0 - (R[s][:, None] + dw * (R[x] - R[w]).T)  # 1 - b: not restarting (a is finite)
        out = np.full(a.shape, np.inf)
        return np.divide(a, rest, out=out, where=rest > 0.0)

    def _choose(self, *, rebuild: bool) -> None:
        """Re-take every level's greedy choice (Eq. 3.25, the batch ladder's tie rule); the columns
        above a changed choice (all of them with ``rebuild``) are rebuilt first."""
        k = self.k
        order = self.order
        if rebuild:
            self._column(0)
            first = 0
        else:
            first = self._first_changed()
        for L in range(first, k):
            done = set(order[:L].tolist())
            cand = [c for c in range(k) if c not in done]
            row = self._scores(L, L + 1)[0].tolist()
            order[L] = _first_lowest(row, cand)
            self._column(L + 1)

    def _first_changed(self) -> int:
        """The first level whose greedy choice differs from ``order`` (``K`` if none), all levels'
        candidates scored at once (:func:`_choices`); that level's choice is taken and the column
        above it rebuilt."""
        k = self.k
        if not k:
            return 0
        order = self.order
        key = order.tobytes()
        if self.used[0] != key:  # level x subtask: switched below the level
            pos = np.empty(k, np.int64)
            pos[order] = np.arange(k)
            self.used = (key, pos[None, :] < np.arange(k)[:, None])
        best = _choices(self._scores(0, k), self.used[1])
        diff = np.flatnonzero(best != order)
        if not len(diff):
            return k
        L = int(diff[0])
        order[L] = best[L]
        self._column(L + 1)
        return L + 1


def _choices(S: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Per row of the scores ``S`` (level x subtask), the greedy choice among the subtasks not
    ``used``: :func:`_first_lowest` over them, vectorised where that is safe.

    When a row's scores near its lowest ``m`` (within ``4 REL_TIE``) all lie within ``REL_TIE / 2`` of
    ``m``, they tie one another and no other score ties any of them, so the pass picks the first of
    them. Otherwise the pass runs over the near scores alone when no other score ties one of them
    (the first near score is then taken when reached, and only near scores can displace it), else
    over all candidates.
    """
    S = np.where(used, np.inf, S)
    m = S.min(axis=1)
    near = S <= m[:, None] / (1.0 - 4 * REL_TIE)
    clear = np.isfinite(m) & (np.where(near, S, -np.inf).max(axis=1) <= m + 0.5 * REL_TIE * m)
    best = near.argmax(axis=1)  # the first near score
    for L in np.flatnonzero(~clear).tolist():
        row = S[L]
        cand = np.flatnonzero(near[L]) if np.isfinite(m[L]) else np.flatnonzero(~used[L])
        others = row[~near[L]]
        if len(others) and np.isfinite(m[L]) and ties(float(others.min()), float(row[cand].max())):
            cand = np.flatnonzero(~used[L])  # a score outside the near ones ties one of them
        best[L] = _first_lowest(row.tolist(), cand.tolist())
    return best


def _first_lowest(row: list[float], cand: list[int]) -> int:
    """The greedy choice among ``cand`` (ascending): the first unless a later one is lower beyond the
    tie rule (as :func:`vaplan.planners.vapplus.ladder`)."""
    best = cand[0]
    for c in cand[1:]:
        if row[c] < row[best] and not ties(row[c], row[best]):
            best = c
    return best
