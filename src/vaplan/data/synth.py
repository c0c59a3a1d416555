"""Synthetic trials: walk the task graph the way the executive would and log every execution.

At each node the plan's mode runs (``node.mode_for(subtask in plan)``); for a mode with several
outcome groups the engine's cheapest group under the plan is the one executed
(:func:`vaplan.engine.chosen_groups`, the rule the executive follows); the outcome is sampled by its
``p`` and the missing mass ``1 - sum(p)`` is a ``fault``. A fault in a group with ``failure_to``
continues at that node after the recovery (a recovery row when ``recovery``, else a gap of
``failure_cost`` on the trial's clock, as outcome costs are); without ``failure_to`` it ends the
trial. Outcomes back to earlier nodes are followed like any other. As in the executive, a trial
past ``max_failures`` failure transitions or ``max_steps`` executions ends there (an abort).
Durations are Gamma-distributed with the file's mean ``cost`` and coefficient of variation ``cv``
(shape ``1/cv**2``), so the fitted costs and probabilities converge to the file's values.

Operators: trial ``k`` (0-based) belongs to operator ``k % operators`` and is that operator's
``k // operators + 1``-th trial. Manual modes of operator ``j`` take ``skill_j`` times as long,
``skill_j = exp(N(0, skill_sd))``. Learning: an operator's ``i``-th trial has manual durations and
manual failure probabilities multiplied by ``1 + learning * 0.5 ** (i - 1)`` (the first trials are
slower and fail more; later ones approach the file). ``operator_tasks`` maps an operator name to
its own task file (e.g. a low performer's manual values, thesis Table 5.3).
"""

from __future__ import annotations

import bisect
import itertools
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vaplan._checks import check_int, check_number
from vaplan.data.schema import arrow_schema
from vaplan.errors import InputError, require
from vaplan.model import RECOVERY

if TYPE_CHECKING:
    from vaplan.model import Task

__all__ = ["synth", "SynthPlan"]


@dataclass(frozen=True)
class SynthPlan:
    """A plan the synthetic executive runs: its autonomous subtasks and its ladder level (or None)."""

    autonomous: frozenset[str]
    level: int | None = None


def _chosen_groups(task, autonomous: frozenset[str]) -> dict[tuple[str, str], int]:
    """(node, mode) -> index of the group the engine takes under this plan (the cheapest)."""
    from vaplan.engine import chosen_groups

    return chosen_groups(task, sorted(autonomous & set(task.switchable)), every_mode=True)


def synth(
    task,
    *,
    trials: int,
    operators: int = 1,
    seed: int = 0,
    levels: Sequence[int] | str | None = None,
    plan: Sequence[str] | None = None,
    cv: float = 0.3,
    skill_sd: float = 0.0,
    learning: float = 0.0,
    retry_rate: float = 0.0,
    recovery: bool = False,
    condition: str = "",
    operator_names: Sequence[str] | None = None,
    operator_tasks: Mapping[str, Task] | None = None,
    trial_prefix: str | None = None,
    max_steps: int = 10_000,
    max_failures: int = 100,
    decimals: int | None = None,
):
    """Sample ``trials`` synthetic trials of ``task`` as an event table (schema of the store).

    Parameters
    ----------
    task
        The :class:`vaplan.model.Task` whose numbers the trials follow.
    trials
        Trials to sample.
    operators
        Operators the trials are dealt to round-robin (see the module docstring).
    seed
        Seed of the sampling; it also names the trials (``s{seed}-k``) unless ``trial_prefix``.
    levels
        ``None``: each switchable subtask is autonomous with probability 1/2 in each trial (the
        thesis' data-collection phase, section 5.2: every module gets data); ``"all"``: trials cycle
        through the VAP+ ladder levels (Alg. 3.1) and record ``level`` and ``plan``; a list of level
        numbers: cycle through those.
    plan
        Run every trial with these autonomous subtasks (records ``plan``; ``level`` if on the ladder).
    cv
        Coefficient of variation of the Gamma durations (0: the file's costs exactly).
    skill_sd
        Spread of the operators' manual speed, ``skill_j = exp(N(0, skill_sd))``.
    learning
        Extra manual time and failure of an operator's first trials: factor
        ``1 + learning * 0.5 ** (i - 1)`` on its ``i``-th trial.
    retry_rate
        Each manual attempt is a soft error (``retry``, re-attempted) with this probability before
        the attempt whose outcome is sampled.
    recovery
        After a fault, log a recovery row (mode ``recovery``) whose duration is Gamma with the
        mean of the faulting group's ``failure_cost``.
    condition
        The ``condition`` column of every row.
    operator_names
        The operators' names (default ``op1..opN``).
    operator_tasks
        Operator name -> that operator's own task (e.g. a low performer's manual values).
    trial_prefix
        Trial ids are this prefix plus a number (default ``s{seed}-``).
    max_steps, max_failures
        Per-trial caps (executions, failure transitions): a trial reaching one ends there.
    decimals
        Log ``start`` and ``end`` rounded to this many decimals (a log's clock resolution, e.g. 2:
        10 ms; the trial's clock itself runs unrounded); default full precision.

    Returns
    -------
    pyarrow.Table
    """
    pa = require("pyarrow", "data")
    trials = check_int(trials, "trials", low=0)
    operators = check_int(operators, "operators", low=1)
    max_steps = check_int(max_steps, "max_steps", low=1)
    max_failures = check_int(max_failures, "max_failures", low=0)
    if decimals is not None:
        decimals = check_int(decimals, "decimals", low=0, high=9)
    check_number(retry_rate, "retry_rate", low=0, high=1, high_open=True)  # 1: every attempt a retry, no end
    cv = check_number(cv, "cv", low=0)
    rng = np.random.default_rng(seed)
    names = _operator_names(operator_names, operators)
    skill = np.exp(rng.normal(0.0, skill_sd, operators)) if skill_sd > 0 else np.ones(operators)
    tasks = {nm: (operator_tasks or {}).get(nm, task) for nm in names}
    prefix = trial_prefix if trial_prefix is not None else f"s{seed}-"
    plans = _plans(task, plan, levels)
    draws = _Draws(seed, cv)
    rules = _Rules(retry_rate, learning, recovery, max_steps, max_failures)
    steps_cache: dict[tuple[str, frozenset], tuple[dict, bool]] = {}
    cols: dict[str, list] = {c: [] for c in arrow_schema().names}
    columns = [cols[c] for c in arrow_schema().names]
    for k in range(trials):
        j = k % operators
        op = names[j]
        tindex = k // operators + 1
        if plans is not None:
            sp = plans[k % len(plans)]
        else:
            sp = SynthPlan(frozenset(s for s in task.switchable if draws.uniform() < 0.5))
        key = (op, sp.autonomous)
        if key not in steps_cache:
            steps_cache[key] = _plan_steps(tasks[op], sp.autonomous)
        steps, uses_manual = steps_cache[key]
        learn = 1.0 + learning * 0.5 ** (tindex - 1)
        rec_plan = ",".join(s for s in task.subtasks if s in sp.autonomous) if plans is not None else ""
        emit = _emitter(columns, (f"{prefix}{k + 1}", op if uses_manual else "", condition, tindex),
                        (sp.level, rec_plan, None), decimals)
        _walk_trial(steps, tasks[op].start, emit, draws, rules, manual_scale=skill[j] * learn, learn=learn)
    return pa.table({c: pa.array(v, arrow_schema().field(c).type) for c, v in cols.items()}, schema=arrow_schema())


def _operator_names(given: Sequence[str] | None, operators: int) -> list[str]:
    """The ``operators`` operators' names: the given ones, then ``op<j>`` for the rest."""
    names = list(given) if given else [f"op{j + 1}" for j in range(operators)]
    if len(names) < operators:
        names += [f"op{j + 1}" for j in range(len(names), operators)]
    return names[:operators]


def _plans(task: Task, plan: Sequence[str] | None, levels: Sequence[int] | str | None) -> list[SynthPlan] | None:
    """The plans the trials cycle through: the one ``plan`` (with its ladder level, if on the
    ladder), the ladder's ``levels``, or ``None`` (a random plan per trial)."""
    if plan is not None:
        bad = [s for s in plan if s not in task.subtasks]
        if bad:
            raise InputError(f"plan names unknown subtask(s): {', '.join(bad)}")
        a = frozenset(plan)
        from vaplan.planners import levels as ladder_of

        sw = set(task.switchable)
        lv = next((x.level for x in ladder_of(task).levels if frozenset(x.autonomous) == a & sw), None)
        return [SynthPlan(a, lv)]
    if levels is None:
        return None
    from vaplan.planners import levels as ladder_of

    ladder = ladder_of(task).levels
    want: list[Any] = [x.level for x in ladder] if levels == "all" else list(levels)
    by = {x.level: x for x in ladder}
    for w in want:
        if w not in by:
            raise InputError(f"no autonomy level {w} (levels 0..{len(ladder) - 1})")
    return [SynthPlan(frozenset(by[w].autonomous), w) for w in want]


def _plan_steps(task: Task, auto: frozenset) -> tuple[dict, bool]:
    """Per node, what the executive does under this plan (mode, subtask, cost, whether manual, the
    chosen group's outcome probabilities and (target, cost) pairs, failure cost and failure_to), and
    whether the plan runs any manual mode."""
    chosen = _chosen_groups(task, auto)
    steps = {}
    uses_manual = False
    for nid, nd in task.nodes.items():
        if nd.is_goal:
            continue
        if nd.kind == "fixed":
            mname = "fixed"
        elif nd.switchable:
            mname = "autonomous" if nd.subtask in auto else "manual"
        else:
            mname = next(iter(nd.modes))
        uses_manual |= mname == "manual"
        m = nd.modes[mname]
        g = m.groups[chosen[(nid, mname)]]
        ps = [o.p for o in g.outcomes]
        steps[nid] = (mname, nd.subtask or "", m.cost, mname == "manual", ps,
                      [(o.to, o.cost) for o in g.outcomes], g.failure_cost, g.failure_to)
    return steps, uses_manual


class _Draws:
    """The trials' random draws, all from one ``random.Random(seed)``: ``uniform()``, and
    ``duration(mean)``, a Gamma duration of that mean with coefficient of variation ``cv`` (0: the
    mean exactly)."""

    def __init__(self, seed: int, cv: float) -> None:
        prng = random.Random(seed)
        gamma = prng.gammavariate
        shape = 1.0 / cv**2 if cv > 0 else None

        def duration(mean: float) -> float:  # a closure: it runs once per execution
            if mean <= 0:
                return 0.0
            if shape is None:
                return float(mean)
            return gamma(shape, mean / shape)

        self.uniform = prng.random
        self.duration = duration


@dataclass(frozen=True)
class _Rules:
    """How a trial runs beyond the file's numbers (see :func:`synth`)."""

    retry_rate: float
    learning: float
    recovery: bool
    max_steps: int
    max_failures: int


def _emitter(columns: list[list], head: tuple, tail: tuple, decimals: int | None) -> Callable[..., None]:
    """``emit(node, subtask, mode, start, end, result, next_node)``: one row appended to the
    columns, between the trial's leading (``head``) and trailing (``tail``) values."""

    def emit(nid, sub, mname, a, b, result, nxt, columns=columns, head=head, tail=tail, decimals=decimals):
        if decimals is not None:
            a, b = round(a, decimals), round(b, decimals)
        for col, v in zip(columns, (*head, nid, sub, mname, a, b, result, nxt, *tail), strict=True):
            col.append(v)

    return emit


def _walk_trial(steps: dict, nid: str, emit: Callable[..., None], draws: _Draws, rules: _Rules, *,
                manual_scale: float, learn: float) -> None:
    """One trial from ``nid`` to a goal, an end after a fault, or a cap: each execution (and its
    retries and recovery) emitted on the trial's clock. Manual durations are scaled by
    ``manual_scale`` (skill and learning) and manual failure by ``learn``."""
    dur, uniform = draws.duration, draws.uniform
    retry_rate, learning, recovery, max_failures = rules.retry_rate, rules.learning, rules.recovery, rules.max_failures
    clock = 0.0
    failures = 0
    for _ in range(rules.max_steps):
        step = steps.get(nid)
        if step is None:  # a goal
            break
        mname, sub, cost, manual, ps, outs, fcost, fto = step
        mean = cost * (manual_scale if manual else 1.0)
        while manual and retry_rate > 0 and uniform() < retry_rate:
            d = dur(mean)
            emit(nid, sub, mname, clock, clock + d, "retry", "")
            clock += d
        if manual and learning > 0:
            f = max(0.0, 1.0 - sum(ps))
            f2 = min(1.0, f * learn)
            ps = [p * ((1.0 - f2) / (1.0 - f)) for p in ps] if f < 1 else ps
        cum = list(itertools.accumulate(ps))
        idx = bisect.bisect_right(cum, uniform())
        d = dur(mean)
        if idx < len(ps):
            to, ocost = outs[idx]
            emit(nid, sub, mname, clock, clock + d, "success", to)
            clock += d + ocost
            nid = to
        else:
            emit(nid, sub, mname, clock, clock + d, "fault", "")
            clock += d
            if recovery:
                r = dur(fcost)
                emit(nid, sub, RECOVERY, clock, clock + r, "success", "")
                clock += r
            elif fto is not None:
                clock += fcost
            if fto is None or failures >= max_failures:
                break
            failures += 1
            nid = fto
