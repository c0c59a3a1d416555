"""Simulated modules and operators that sample executions from a task file's parameters.

Outcomes: at a node the module follows the outcome group the executive chose (``ctx.group``); it
reaches outcome ``o`` with probability ``o.p`` and faults with the missing mass ``1 - sum p``
(the ``vaplan/1`` semantics, Eq. 3.13-3.15).

Durations: gamma-distributed with mean = the mode's ``cost`` and coefficient of variation ``cv``
(shape ``k = 1 / cv^2``, scale ``cost / k``); also ``"exponential"`` (cv = 1), ``"lognormal"``
(``sigma^2 = ln(1 + cv^2)``, ``mu = ln(cost) - sigma^2 / 2``) and ``"fixed"`` (always ``cost``). Every
distribution has mean ``cost``, so the mean simulated trial cost of a plan is the planner's E(start).

Simulated operators (manual modules only) have a skill that improves over ``trial_index`` (the thesis'
learning effect, Tables 6.1 -> 6.2): at their ``t``-th trial durations are scaled by
``time_factor(t) = 1 + (time_factor0 - 1) * exp(-learning_rate * (t - 1))`` and the fault probability
by ``fault_factor(t)`` (same form, capped at 1; the outcome probabilities shrink in proportion).
Factors of 1 reproduce the file exactly (the file describing the trained operator).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaplan._checks import check_number, reject
from vaplan.errors import PlanError
from vaplan.model import MANUAL, Task
from vaplan.runtime.outcomes import Fault, Retry, Success
from vaplan.sim.seeds import seed_of

__all__ = ["DURATIONS", "SimulatedOperator", "SimulatedModules", "make_operators", "duration_sampler"]

DURATIONS = ("gamma", "exponential", "lognormal", "fixed")


@dataclass(frozen=True)
class SimulatedOperator:
    """A simulated human operator: initial slowness/fault factors that decay towards 1 with practice.

    On trial ``t`` a factor ``f0`` is ``1 + (f0 - 1) exp(-learning_rate (t - 1))``.

    Attributes
    ----------
    name : str
        The operator's id.
    time_factor0 : float
        Manual durations are multiplied by this on the first trial.
    fault_factor0 : float
        Manual failure probabilities are multiplied by this on the first trial.
    learning_rate : float
        How fast both factors decay towards 1.
    """

    name: str
    time_factor0: float = 1.0
    fault_factor0: float = 1.0
    learning_rate: float = 0.0

    def time_factor(self, trial_index: int | None) -> float:
        t = 1 if trial_index is None else trial_index
        return 1.0 + (self.time_factor0 - 1.0) * math.exp(-self.learning_rate * (t - 1))

    def fault_factor(self, trial_index: int | None) -> float:
        t = 1 if trial_index is None else trial_index
        return 1.0 + (self.fault_factor0 - 1.0) * math.exp(-self.learning_rate * (t - 1))


def make_operators(m: int, *, seed: int = 0) -> list[SimulatedOperator]:
    """``m`` simulated operators ``op1..opm`` with skills drawn from a fixed seed.

    Initial time factors are in [1.0, 1.8], fault factors in [1.0, 2.5], learning rates in
    [0.3, 1.0].

    Parameters
    ----------
    m : int
        The number of operators.
    seed : int, default 0
        The seed their skills are drawn from.

    Returns
    -------
    list of SimulatedOperator
    """
    rng = random.Random(f"operators-{seed}")
    return [SimulatedOperator(f"op{i + 1}", rng.uniform(1.0, 1.8), rng.uniform(1.0, 2.5), rng.uniform(0.3, 1.0))
            for i in range(m)]


def _stream(draw: Callable[[int], Any], block: int = 4096) -> Iterator[float]:
    while True:
        yield from draw(block).tolist()


def duration_sampler(kind: str, cv: float, rng: np.random.Generator) -> Callable[[], float] | None:
    """A function returning unit-mean samples of the named distribution.

    A duration is ``cost *`` a sample (all four are scale families). Samples are drawn from
    ``rng`` in blocks (NumPy), so one draw costs well under a microsecond.

    Parameters
    ----------
    kind : {"gamma", "exponential", "lognormal", "fixed"}
        The distribution.
    cv : float
        Its coefficient of variation, a positive number (ignored by ``exponential``, whose CV
        is 1, and ``fixed``).
    rng : numpy.random.Generator
        The source of randomness.

    Returns
    -------
    callable or None
        A no-argument sampler, or ``None`` for ``fixed``.

    Raises
    ------
    vaplan.errors.PlanError
        For an unknown distribution or a ``cv`` that is not a positive number.
    """
    if kind not in DURATIONS:
        raise PlanError(f"unknown duration distribution {kind!r}; choose from {', '.join(DURATIONS)}")
    if kind == "fixed":
        return None
    if kind == "exponential":
        return _stream(lambda n: rng.exponential(1.0, n)).__next__
    if not (isinstance(cv, int | float) and cv > 0 and math.isfinite(cv)):
        reject(cv, "cv", f"a positive number for {kind} durations", shown=repr(cv), error=PlanError)
    if kind == "gamma":
        k = 1.0 / (cv * cv)
        return _stream(lambda n: rng.gamma(k, 1.0 / k, n)).__next__
    s2 = math.log1p(cv * cv)
    return _stream(lambda n: rng.lognormal(-s2 / 2, math.sqrt(s2), n)).__next__


def _seed(seed: int | str | None) -> int | None:
    """NumPy seeds must be integers; strings (e.g. ``"7-500"``) are hashed stably (:func:`seed_of`)."""
    if seed is None or isinstance(seed, int):
        return seed
    return seed_of(seed)


class SimulatedModules:
    """A module provider for :class:`~vaplan.runtime.Executive` (``modules=``) sampling from ``task``.

    Parameters
    ----------
    task : Task
        The simulated world (the planner may believe other numbers).
    seed : int or str, optional
    duration : {"gamma", "exponential", "lognormal", "fixed"}
    cv : float
        Coefficient of variation of the durations (gamma, lognormal).
    operators : mapping of operator id -> SimulatedOperator, optional
        Skills applied to manual modules, by ``ctx.operator_id``.
    retry_p : float
        Probability that a manual execution is a soft error (a retry) before its outcome is drawn.
    """

    def __init__(self, task: Task, *, seed: int | str | None = None, duration: str = "gamma", cv: float = 0.3,
                 operators: dict[str, SimulatedOperator] | None = None, retry_p: float = 0.0) -> None:
        self.task = task
        self.rng = np.random.default_rng(_seed(seed))
        self.sample = duration_sampler(duration, cv, self.rng)
        self.uniform = _stream(self.rng.random).__next__
        self.operators = dict(operators or {})
        check_number(retry_p, "retry_p", low=0, high=1, high_open=True, error=PlanError)
        self.retry_p = retry_p

    def module_for(self, node: str, mode: str):
        n = self.task.nodes[node]
        md = n.modes.get(mode)
        if md is None:
            return None
        groups = []
        for g in md.groups:
            cum, acc = [], 0.0
            for o in g.outcomes:
                acc += o.p
                cum.append(acc)
            groups.append((tuple(cum), tuple(o.to for o in g.outcomes), acc))
        mean = md.cost
        rnd = self.uniform
        unit = self.sample
        sample = (lambda m: m) if unit is None else (lambda m: m * unit())
        reason = f"simulated {mode} fault at {node}"
        if mode != MANUAL or (not self.operators and self.retry_p == 0.0):
            def simulated(ctx, groups=groups, mean=mean):
                cum, tos, _ = groups[ctx.group]
                d = sample(mean)
                u = rnd()
                for i, c in enumerate(cum):
                    if u < c:
                        return Success(tos[i], d)
                return Fault(reason, d)
            return simulated

        operators = self.operators
        retry_p = self.retry_p

        def simulated_manual(ctx, groups=groups, mean=mean):
            cum, tos, total = groups[ctx.group]
            op = operators.get(ctx.operator_id)
            tf = ff = 1.0
            if op is not None:
                tf = op.time_factor(ctx.trial_index)
                ff = op.fault_factor(ctx.trial_index)
            d = sample(mean * tf)
            if retry_p and rnd() < retry_p:
                return Retry("simulated soft error", d)
            scale = 1.0
            if ff != 1.0 and total < 1.0:
                q = min(1.0, (1.0 - total) * ff)
                scale = (1.0 - q) / total
            u = rnd()
            for i, c in enumerate(cum):
                if u < c * scale:
                    return Success(tos[i], d)
            return Fault(reason, d)

        return simulated_manual
