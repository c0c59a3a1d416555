"""Fitting module probabilities and costs from trials (thesis sections 5.2, 5.3, 6.2, 6.3).

Counting rules (``attribution``):

``local`` (default; the ``vaplan/1`` semantics, failure is the missing mass where it happens)
    A ``fault`` is a failure of the execution where it occurred; a ``success`` counts towards its
    ``next_node``; ``p`` of an outcome = its count / executions; ``cost`` = mean execution time.
    A ``retry`` row is folded into the attempt that follows it at the same node and mode in the same
    trial: its time is added to that execution's cost, so ``p`` is the probability that a *visit*
    eventually succeeds. With ``retry_as_failure`` every row is an execution and a retry is a failed
    one, so ``p`` is the per-*attempt* success probability and ``cost`` the mean attempt time.
``thesis`` (sections 5.2 and 6.2 as published)
    "A failure instance is recorded for all modules", "applies an error count to all modules used
    up to the time of the fault"; a manual re-try is "a failure state for that specific subtask
    module". Every row is an execution; a ``retry`` is a failed execution of that module; a ``fault`` is a
    failed execution where it happened and charges every *module* (an ``autonomous`` or ``manual``
    execution; fixed steps are not modules) run before it in the same trial with a failure too. A
    trial that goes on after a fault (a restart) and faults again charges the modules of the new
    pass: a module counts as failed when any fault of its trial comes after it. ``cost`` is the
    mean time of an attempt (a retry is one). This blames earlier modules for later faults, biasing
    their ``p`` downwards.

Uncertainty: each outcome's ``p`` has the equal-tailed credible interval of its Beta posterior under
a uniform Beta(1, 1) prior, ``Beta(1 + k, 1 + n - k)``; a cost has a percentile bootstrap interval
of the mean (``n_boot`` resamples; for n > 1000 the normal approximation of the mean is used).
Failure costs are measured from *recovery rows* (``mode = recovery`` right after a fault of the
same trial and node: the recovery time); otherwise they are kept from the skeleton. *Hold rows*
(``mode = hold``: the robot held still) are not module time and are left out entirely.

Failure destinations: after a ``fault`` the process went to the node of the trial's next execution
(recovery rows skipped); a fault that is the trial's last execution was terminal (an abort). Per
mode the destinations are counted and each group's ``failure_to`` becomes the most frequent one
(``None`` when most faults ended the trial); the annotation ``x-failure-destinations`` keeps every
destination seen with its count ``n``, share ``p`` and the Beta credible interval ``p_ci`` of that
share (terminal failures under the key ``(abort)``), and a ``note`` says when several destinations
were seen: a group has one ``failure_to``, so a second frequent destination is a modelling decision
(a group of its own, Models I/II), not something a fit invents.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from vaplan._checks import check_number
from vaplan._text import plural
from vaplan.errors import InputError, VaplanWarning, require
from vaplan.model import HOLD, RECOVERY, ROW_MODES

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.model import Group, Mode, Outcome, Task

__all__ = ["ModeFit", "OutcomeFit", "FitResult", "fit", "fit_groups", "group_file_name", "ATTRIBUTIONS", "FIT_COLUMNS"]

#: The event columns :func:`fit` reads (load only these, plus any ``--by`` keys, to fit faster).
FIT_COLUMNS: tuple[str, ...] = ("trial_id", "node", "mode", "result", "next_node", "start", "end")

ATTRIBUTIONS = ("local", "thesis")
#: The key of terminal failures (aborts) in ``x-failure-destinations``.
ABORT_KEY = "(abort)"
PRIOR = (1.0, 1.0)
P_FLOOR = 1e-6
NORMAL_ABOVE = 1000


@dataclass(frozen=True)
class OutcomeFit:
    to: str
    k: float
    p: float
    p_ci: tuple[float, float]


@dataclass(frozen=True)
class ModeFit:
    """What the data said about one mode of one node.

    Attributes
    ----------
    node, mode : str
        The node and the mode.
    n : int
        Executions observed.
    observed : bool
        Whether the data held any execution (else the file's values were kept).
    cost : float
        The fitted mean cost mu.
    cost_ci : tuple of float or None
        Its bootstrap interval (None without data).
    groups : tuple of tuple of OutcomeFit
        Per outcome group, each outcome's count ``k``, share ``p`` and Beta interval ``p_ci``.
    failure_cost : tuple of float
        Per group, the fitted failure cost.
    failure_cost_ci : tuple of (tuple of float or None)
        Per group, its interval.
    recovery_rows : int
        Recovery rows the failure costs were measured from.
    failure_destinations : Mapping of str or None to int
        Where failures continued, with counts (None: the trial ended).
    failure_to : str or None
        The fitted ``failure_to`` (the most frequent destination; the skeleton's without data).
    """

    node: str
    mode: str
    n: int
    observed: bool
    cost: float
    cost_ci: tuple[float, float] | None
    groups: tuple[tuple[OutcomeFit, ...], ...]
    failure_cost: tuple[float, ...]
    failure_cost_ci: tuple[tuple[float, float] | None, ...]
    recovery_rows: int
    failure_destinations: Mapping[str | None, int] = field(default_factory=dict)
    failure_to: str | None = None

    @property
    def path(self) -> str:
        return f"nodes.{self.node}.{self.mode}"


@dataclass(frozen=True)
class FitResult:
    """A fitted task plus the per-mode numbers behind it.

    Attributes
    ----------
    task : Task
        The fitted task (validated ``vaplan/1``).
    modes : tuple of ModeFit
        What the data said about each mode of each node.
    attribution : str
        ``"local"`` or ``"thesis"`` (how failure costs are attributed).
    retry_as_failure : bool
        Whether retries were counted as failures.
    events : int
        The number of events fitted.
    warnings : tuple of str
        Problems found in the data (few executions, unobserved modes, ...).
    """

    task: Task
    modes: tuple[ModeFit, ...]
    attribution: str
    retry_as_failure: bool
    events: int
    warnings: tuple[str, ...]

    def to_dict(self) -> dict:
        """The JSON of ``vaplan fit --json`` (beside its ``output`` key).

        Returns
        -------
        dict
            Keys ``attribution``, ``retry_as_failure``, ``events``, ``warnings`` and ``modes``:
            per mode ``path``, ``n``, ``observed``, ``cost``, ``cost_ci``, ``recovery_rows``,
            ``failure_to``, ``failure_destinations`` and ``groups`` (lists of ``{"to", "k", "p", "p_ci"}``).
        """
        return {
            "attribution": self.attribution,
            "retry_as_failure": self.retry_as_failure,
            "events": self.events,
            "warnings": list(self.warnings),
            "modes": [
                {
                    "path": m.path, "n": m.n, "observed": m.observed, "cost": m.cost,
                    "cost_ci": list(m.cost_ci) if m.cost_ci else None,
                    "recovery_rows": m.recovery_rows,
                    "failure_to": m.failure_to,
                    "failure_destinations": {ABORT_KEY if d is None else d: k for d, k in m.failure_destinations.items()},
                    "groups": [[{"to": o.to, "k": o.k, "p": o.p, "p_ci": list(o.p_ci)} for o in g] for g in m.groups],
                }
                for m in self.modes
            ],
        }


def _beta_ci(k: np.ndarray, n: np.ndarray, level: float) -> tuple[np.ndarray, np.ndarray]:
    """Equal-tailed credible interval of Beta(a + k, b + n - k)."""
    stats = require("scipy.stats", "data")
    a = PRIOR[0] + k
    b = PRIOR[1] + np.maximum(n - k, 0.0)
    lo = stats.beta.ppf((1 - level) / 2, a, b)
    hi = stats.beta.ppf(1 - (1 - level) / 2, a, b)
    return lo, hi


def _mean_ci(x: np.ndarray, level: float, n_boot: int, rng) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (normal approximation for large samples)."""
    n = len(x)
    if n == 0:
        return (math.nan, math.nan)
    if n == 1 or float(x.min()) == float(x.max()):
        return (float(x[0]), float(x[0]))
    alpha = (1 - level) / 2
    if n > NORMAL_ABOVE:
        from statistics import NormalDist

        z = NormalDist().inv_cdf(1 - alpha)
        se = float(x.std(ddof=1)) / math.sqrt(n)
        m = float(x.mean())
        return (max(0.0, m - z * se), m + z * se)
    means = np.empty(n_boot)
    step = max(1, 2_000_000 // n)
    for lo in range(0, n_boot, step):
        hi = min(n_boot, lo + step)
        means[lo:hi] = x[rng.integers(0, n, (hi - lo, n))].mean(axis=1)
    return (float(np.quantile(means, alpha)), float(np.quantile(means, 1 - alpha)))


def _codes(values, universe: Sequence[str]) -> np.ndarray:
    pa = require("pyarrow", "data")
    pc = require("pyarrow.compute", "data")
    return np.asarray(pc.fill_null(pc.index_in(values, value_set=pa.array(list(universe), pa.string())), -1))


def fit(
    task,
    events,
    *,
    attribution: str = "local",
    retry_as_failure: bool = False,
    min_n: int = 10,
    level: float = 0.95,
    n_boot: int = 1000,
    seed: int = 0,
    label: str | None = None,
    warn: bool = True,
) -> FitResult:
    """Fit every mode's outcome ``p`` and ``cost`` of ``task`` (the skeleton) from ``events``.

    Parameters
    ----------
    task
        The skeleton :class:`vaplan.model.Task` (structure, outcome costs, default values).
    events
        A pyarrow Table in the store's schema (e.g. ``TrialStore.events()``).
    attribution
        ``"local"`` or ``"thesis"`` (see the module docstring).
    retry_as_failure
        Count every ``retry`` row as a failed execution (``p`` per attempt) instead of folding it
        into the attempt that follows (``p`` per visit); see the module docstring.
    min_n
        Modes with fewer executions are warned about (:class:`vaplan.errors.VaplanWarning`).
    level
        The credible / confidence level of the intervals, in (0, 1).
    n_boot
        Bootstrap resamples for a cost's interval.
    seed
        Seed of the bootstrap.
    label
        Appended to the fitted task's name in parentheses (a group's label).
    warn
        Emit the warnings (they are in the result's ``warnings`` either way).

    Returns
    -------
    FitResult
        ``.task`` is the fitted task (validated ``vaplan/1``) with annotations ``n``, ``p_ci``,
        ``cost_ci``, ``failure_cost_ci``, ``observed``, ``source`` and ``note``.
    """
    if attribution not in ATTRIBUTIONS:
        raise InputError(f"unknown attribution {attribution!r} (local or thesis)", place="--attribution")
    check_number(level, "credible level", low=0, high=1, low_open=True, high_open=True)
    node_ids = list(task.nodes)
    notes: list[str] = []
    rows = _decode(events, node_ids, notes)
    executions, recoveries = _split_recoveries(rows, notes)
    evidence = _evidence(executions, recoveries, node_ids, attribution, retry_as_failure)
    estimate = _Estimate(level, n_boot, np.random.default_rng(seed), min_n,
                         f"measured ({attribution}{', retry as failure' if retry_as_failure else ''})")
    fitted_modes: list[ModeFit] = []
    new_nodes = dict(task.nodes)
    thin: list[str] = []
    unobserved: list[str] = []
    for nid, nd in task.nodes.items():
        if nd.is_goal:
            continue
        new_modes = dict(nd.modes)
        for mname, md in nd.modes.items():
            new_modes[mname], mode_fit = _fit_mode(nid, mname, md, evidence, estimate)
            fitted_modes.append(mode_fit)
            if not mode_fit.observed:
                unobserved.append(mode_fit.path)
            elif mode_fit.n < min_n:
                thin.append(f"{mode_fit.path} (n={mode_fit.n})")
        new_nodes[nid] = replace(nd, modes=MappingProxyType(new_modes))
    fitted = _revalidated(replace(task, nodes=MappingProxyType(new_nodes)), task, label)
    where = f" [{label}]" if label else ""
    if unobserved:
        notes.append(f"{plural(len(unobserved), 'mode')} never observed, skeleton values kept{where}: {', '.join(unobserved)}")
    if thin:
        notes.append(f"thin data (n < {min_n}){where}: {', '.join(thin)}")
    if warn:
        for msg in notes:
            warnings.warn(msg, VaplanWarning, stacklevel=2)
    return FitResult(fitted, tuple(fitted_modes), attribution, retry_as_failure, events.num_rows, tuple(notes))


@dataclass(frozen=True)
class _Rows:
    """Rows of a trial log as code arrays (node and next node: index in the skeleton, -1 unknown;
    mode: index in :data:`~vaplan.model.ROW_MODES`; result: success 0, retry 1, fault 2; trial:
    a number per trial id; dur: end - start)."""

    node: np.ndarray
    mode: np.ndarray
    res: np.ndarray
    nxt: np.ndarray
    trial: np.ndarray
    dur: np.ndarray

    def take(self, sel: np.ndarray) -> _Rows:
        return _Rows(*(a[sel] for a in (self.node, self.mode, self.res, self.nxt, self.trial, self.dur)))


@dataclass(frozen=True)
class _Recoveries:
    """The recovery rows: per row, the key (``node * len(ROW_MODES) + mode``) of the faulted
    execution it follows (-1: it follows none), and its duration."""

    key: np.ndarray
    dur: np.ndarray


@dataclass(frozen=True)
class _Evidence:
    """The executions, counted by the attribution rule, and the recovery rows; an execution's key
    is ``node * len(ROW_MODES) + mode``."""

    node_ids: list[str]
    key: np.ndarray
    weight: np.ndarray  # 1 for a row that is an execution, 0 for a retry folded into the next one
    fail: np.ndarray  # counted as a failed execution
    is_fault: np.ndarray
    cost: np.ndarray  # the time an execution stands for (its folded retries' time included)
    nxt: np.ndarray
    after: np.ndarray  # the node the trial ran next (-1: it ended there)
    recoveries: _Recoveries


@dataclass(frozen=True)
class _Estimate:
    """How the estimates are made: interval level, bootstrap size and generator, the thin-data
    threshold, and the ``source`` annotation of a measured mode."""

    level: float
    n_boot: int
    rng: np.random.Generator
    min_n: int
    source: str


def _decode(events, node_ids: Sequence[str], notes: list[str]) -> _Rows:
    """The rows of ``events`` as codes in trial order (then start time, then row order), hold rows
    left out (time held is not module time); a note counts rows naming unknown nodes."""
    pc = require("pyarrow.compute", "data")
    N = events.num_rows
    if not N:
        empty = np.zeros(0, dtype=np.int64)
        return _Rows(empty, empty, empty, empty, empty, np.zeros(0))
    mode = _codes(events.column("mode"), ROW_MODES)
    trial = np.asarray(pc.dictionary_encode(events.column("trial_id")).combine_chunks().indices).astype(np.int64)
    start = np.asarray(pc.fill_null(events.column("start"), 0.0))
    rows = _Rows(_codes(events.column("node"), node_ids), mode,
                 _codes(events.column("result"), ("success", "retry", "fault")),
                 _codes(events.column("next_node"), node_ids), trial,
                 np.asarray(pc.fill_null(events.column("end"), 0.0)) - start)
    order = np.lexsort((np.arange(N), start, trial))
    rows = rows.take(order[mode[order] != ROW_MODES.index(HOLD)])
    unknown = int((rows.node < 0).sum())
    if unknown:
        notes.append(f"{plural(unknown, 'event')} name{'s' if unknown == 1 else ''} nodes the skeleton does not have; ignored")
    return rows


def _split_recoveries(rows: _Rows, notes: list[str]) -> tuple[_Rows, _Recoveries]:
    """The executions at known nodes, and the recovery rows, each attached to the last execution
    before it when that is a fault at its node in its trial (a note counts the others, ignored)."""
    is_rec = rows.mode == ROW_MODES.index(RECOVERY)
    pos = np.arange(len(rows.node))
    last_exec = np.maximum.accumulate(np.where(~is_rec, pos, -1)) if len(pos) else pos
    rec_idx = np.flatnonzero(is_rec)
    prev = last_exec[rec_idx] if len(rec_idx) else rec_idx
    okrec = (prev >= 0)
    okrec[okrec] &= ((rows.trial[prev[okrec]] == rows.trial[rec_idx[okrec]]) & (rows.res[prev[okrec]] == 2)
                     & (rows.node[prev[okrec]] == rows.node[rec_idx[okrec]]))
    if len(rec_idx) and (~okrec).any():
        notes.append(f"{plural(int((~okrec).sum()), 'recovery row')} not following a fault at their node; ignored")
    rec_key = (np.where(okrec, rows.node[prev.clip(0)] * len(ROW_MODES) + rows.mode[prev.clip(0)], -1)
               if len(rec_idx) else rec_idx)
    return rows.take(~is_rec & (rows.node >= 0)), _Recoveries(rec_key, rows.dur[rec_idx])


def _evidence(ex: _Rows, recoveries: _Recoveries, node_ids: list[str], attribution: str,
              retry_as_failure: bool) -> _Evidence:
    """The executions counted by the attribution rule (see the module docstring): which count as
    failed, the time each stands for, and which are executions at all."""
    M = len(ex.node)
    after = np.full(M, -1, dtype=np.int64)
    if M > 1:
        after[:-1] = np.where(ex.trial[1:] == ex.trial[:-1], ex.node[1:], -1)
    fail = ex.res != 0  # retry or fault
    cost = ex.dur.copy()
    weight = np.ones(M)
    if attribution == "local" and not retry_as_failure and M:
        cost, weight = _fold_retries(ex)
    elif attribution == "thesis" and M:
        fail = fail | _charged_by_faults(ex.trial, ex.mode, ex.res)
    return _Evidence(node_ids, ex.node * len(ROW_MODES) + ex.mode, weight, fail, ex.res == 2, cost, ex.nxt,
                     after, recoveries)


def _fold_retries(ex: _Rows) -> tuple[np.ndarray, np.ndarray]:
    """Each retry folded into the attempt that follows it at the same node and mode in the same
    trial: per row, the time of its chain of attempts, and its weight (0 for a folded retry)."""
    M = len(ex.node)
    same_next = np.zeros(M, dtype=bool)
    same_next[:-1] = (ex.trial[1:] == ex.trial[:-1]) & (ex.node[1:] == ex.node[:-1]) & (ex.mode[1:] == ex.mode[:-1])
    folded = (ex.res == 1) & same_next  # a retry followed by its re-attempt
    # chain ids: a row starts a new chain unless the previous row is a folded retry
    starts = np.ones(M, dtype=bool)
    starts[1:] = ~folded[:-1]
    chain = np.cumsum(starts) - 1
    chain_cost = np.bincount(chain, weights=ex.dur)
    return chain_cost[chain], (~folded).astype(float)


def _fit_mode(nid: str, mname: str, md: Mode, ev: _Evidence, est: _Estimate) -> tuple[Mode, ModeFit]:
    """One mode fitted from its executions: the new mode (annotated) and its :class:`ModeFit`; a
    mode without executions keeps the skeleton's values."""
    node_ids = ev.node_ids
    mode_key = node_ids.index(nid) * len(ROW_MODES) + ROW_MODES.index(mname)
    sel = (ev.key == mode_key) & (ev.weight > 0)
    n = int(sel.sum())
    rec = ev.recoveries.dur[ev.recoveries.key == mode_key] if len(ev.recoveries.key) else np.zeros(0)
    if n == 0:
        ann = dict(md.annotations)
        ann.update(n=0, observed=False, source="skeleton (no executions in the data)")
        return (replace(md, annotations=MappingProxyType(ann)),
                ModeFit(nid, mname, 0, False, md.cost, None, (), tuple(g.failure_cost for g in md.groups),
                        (None,) * len(md.groups), 0))
    dest_counts = np.bincount(ev.after[(ev.key == mode_key) & ev.is_fault] + 1, minlength=len(node_ids) + 1)
    fto, dest_ann, dest_note = _destinations(dest_counts, node_ids, md.groups[0].failure_to, est.level)
    costs = ev.cost[sel]
    cost = float(costs.mean())
    cost_ci = _mean_ci(costs, est.level, est.n_boot, est.rng)
    succ_next = ev.nxt[sel & ~ev.fail]
    n_fail = n - len(succ_next)
    counts = np.bincount(succ_next[succ_next >= 0], minlength=len(node_ids)).astype(float)
    # a success to a target counts for the first group holding it; failures are shared
    # among groups in proportion to their successes (all groups if none succeeded)
    owner: dict[str, int] = {}
    for gi, g in enumerate(md.groups):
        for o in g.outcomes:
            owner.setdefault(o.to, gi)
    gsucc = np.array([sum(counts[node_ids.index(o.to)] for o in g.outcomes if owner[o.to] == gi) for gi, g in enumerate(md.groups)])
    share = gsucc / gsucc.sum() if gsucc.sum() > 0 else np.ones(len(md.groups))
    new_groups = []
    gfits: list[tuple[OutcomeFit, ...]] = []
    fcosts: list[float] = []
    fcis: list[tuple[float, float] | None] = []
    for gi, g in enumerate(md.groups):
        attributed = gsucc[gi] + n_fail * share[gi]
        successes = np.array([counts[node_ids.index(o.to)] if owner[o.to] == gi else 0.0 for o in g.outcomes])
        if attributed <= 0:
            new_groups.append(replace(g, annotations=MappingProxyType({**g.annotations, "note": "no executions attributed to this group; skeleton values kept"})))
            gfits.append(())
            fcosts.append(g.failure_cost)
            fcis.append(None)
            continue
        outcomes, ofits = _fit_outcomes(g, successes, attributed, est.level)
        group_ann = dict(g.annotations)
        fc, fc_ci = _failure_cost(g, rec, est, group_ann)
        if md.grouped:
            group_ann["n"] = int(round(attributed))
        g_to = g.failure_to
        if dest_ann:
            g_to = fto
            if md.grouped:  # a single-group mode keeps them on the mode (as the file writes them)
                _annotate_destinations(group_ann, dest_ann, dest_note)
        new_groups.append(replace(g, outcomes=outcomes, failure_cost=_r(fc, 3), failure_to=g_to,
                                  annotations=MappingProxyType(group_ann)))
        gfits.append(ofits)
        fcosts.append(fc)
        fcis.append(fc_ci)
    ann = dict(md.annotations)
    ann.update(n=n, cost_ci=[_r(max(0.0, cost_ci[0]), 3), _r(cost_ci[1], 3)], observed=True, source=est.source)
    if n < est.min_n:
        ann["note"] = f"thin data: only {n} executions (< {est.min_n}); the estimates are rough"
    if dest_ann and not md.grouped:
        _annotate_destinations(ann, dest_ann, dest_note)
    dests = {None if i == 0 else node_ids[i - 1]: int(k) for i, k in enumerate(dest_counts) if k > 0}
    return (replace(md, cost=_r(cost, 3), groups=tuple(new_groups), annotations=MappingProxyType(ann)),
            ModeFit(nid, mname, n, True, cost, cost_ci, tuple(gfits), tuple(fcosts), tuple(fcis),
                    int(len(rec)), MappingProxyType(dests), fto if dests else md.groups[0].failure_to))


def _fit_outcomes(g: Group, successes: np.ndarray, attributed: float,
                  level: float) -> tuple[tuple[Outcome, ...], tuple[OutcomeFit, ...]]:
    """A group's outcomes with ``p`` = successes / attributed executions (floored, Beta intervals
    and counts as annotations), and their :class:`OutcomeFit`."""
    lo, hi = _beta_ci(successes, np.full(len(successes), attributed), level)
    ps = _floor_probs(successes / attributed)
    outs = []
    ofits = []
    for o, p, k, a, b in zip(g.outcomes, ps, successes, lo, hi, strict=True):
        out_ann = {**o.annotations, "n": int(round(k)), "p_ci": [_r(a), _r(b)]}
        if k == 0:
            out_ann["note"] = f"never taken in {attributed:g} executions; p set to {P_FLOOR:g} (the format needs p > 0)"
        outs.append(replace(o, p=float(p), annotations=MappingProxyType(out_ann)))
        ofits.append(OutcomeFit(o.to, float(k), float(p), (float(a), float(b))))
    return tuple(outs), tuple(ofits)


def _failure_cost(g: Group, rec: np.ndarray, est: _Estimate, ann: dict) -> tuple[float, tuple[float, float] | None]:
    """A group's failure cost: the mean of its recovery rows with a bootstrap interval, else the
    skeleton's; ``ann`` gets the interval and where the value came from."""
    if not len(rec):
        ann["x-failure-cost"] = "skeleton (no recovery rows)"
        return g.failure_cost, None
    ci = _mean_ci(rec, est.level, est.n_boot, est.rng)
    ann.update({"failure_cost_ci": [_r(ci[0]), _r(ci[1])], "x-failure-cost": f"measured from {plural(len(rec), 'recovery row')}"})
    return float(rec.mean()), ci


def _annotate_destinations(ann: dict, destinations: dict, note: str | None) -> None:
    """``ann`` gets the ``x-failure-destinations`` annotation, and the note appended to its own."""
    ann["x-failure-destinations"] = destinations
    if note:
        ann["note"] = f"{ann['note']}; {note}" if ann.get("note") else note


def _revalidated(fitted: Task, skeleton: Task, label: str | None) -> Task:
    """The fitted task named after its group's label, re-read as ``vaplan/1`` (checked, with the
    skeleton's source)."""
    from vaplan.model import parse_task, task_to_dict

    if label is not None:
        fitted = replace(fitted, name=f"{skeleton.name} ({label})")
    return parse_task(task_to_dict(fitted), source=skeleton.source or "<fit>", warn=False)


def _charged_by_faults(trial: np.ndarray, mode: np.ndarray, res: np.ndarray) -> np.ndarray:
    """The executions the thesis' counting charges with a later fault: every module (autonomous or
    manual execution) run before a fault of the same trial (rows in trial order, codes of
    :data:`~vaplan.model.ROW_MODES` and ``success, retry, fault``). A trial that restarts after a fault and faults
    again charges the modules of its new pass too, so a module is charged when any fault of its
    trial comes after it: when it is before the trial's *last* fault."""
    M = len(trial)
    pos = np.arange(M)
    last_fault = np.full(int(trial.max()) + 1, -1)
    np.maximum.at(last_fault, trial, np.where(res == 2, pos, -1))
    module = (mode == ROW_MODES.index("autonomous")) | (mode == ROW_MODES.index("manual"))
    return module & (pos <= last_fault[trial])


def _destinations(counts: np.ndarray, node_ids: Sequence[str], skeleton: str | None, level: float):
    """From fault-destination counts (index 0: the trial ended, i + 1: node i) -> the fitted
    ``failure_to`` (the most frequent; the skeleton's on a tie), the ``x-failure-destinations``
    annotation and a note when several destinations were seen. No faults: ``(skeleton, {}, None)``."""
    total = int(counts.sum())
    if total == 0 or (skeleton is None and counts[0] == total):
        return skeleton, {}, None  # nothing new: no faults, or terminal ones where the skeleton says so
    names = [None, *node_ids]
    top = counts.max()
    best = int(np.argmax(counts))
    if skeleton is not None and counts[names.index(skeleton)] == top:
        best = names.index(skeleton)
    elif skeleton is None and counts[0] == top:
        best = 0
    seen = np.flatnonzero(counts)
    lo, hi = _beta_ci(counts[seen].astype(float), np.full(len(seen), float(total)), level)
    ann = {}
    for i, a, b in zip(seen, lo, hi, strict=True):
        ann[ABORT_KEY if i == 0 else names[i]] = {"n": int(counts[i]), "p": _r(counts[i] / total), "p_ci": [_r(a), _r(b)]}
    note = None
    if len(seen) > 1:
        chosen = ABORT_KEY if best == 0 else names[best]
        parts = ", ".join(f"{k} {v['n']}" for k, v in ann.items())
        note = (f"failures went to several places ({parts} of {total}); failure_to is the most frequent, "
                f"{chosen} ({counts[best] / total:.0%}); a group has one destination, so model a frequent "
                "second one as a group of its own")
    return names[best], ann, note


def _r(x: float, digits: int = 6) -> float:
    return float(round(float(x), digits))


def _floor_probs(ps: np.ndarray) -> np.ndarray:
    """Round to 6 decimals without exceeding 1 in sum; zero counts get :data:`P_FLOOR`."""
    q = np.floor(ps * 1e6) / 1e6
    q = np.where(q <= 0, P_FLOOR, q)
    excess = q.sum() - 1.0
    if excess > 0:
        i = int(np.argmax(q))
        q[i] = max(P_FLOOR, q[i] - excess - 1e-12)
    return q


def group_file_name(key: Mapping[str, object]) -> str:
    """The file name (without ``.yaml``) of one ``--by`` group: values joined by ``__``.

    Distinct groups get distinct names: a value that had to be changed to be a safe file name
    (``op 1``, ``op/1``) gets a short hash of itself (``op 1`` and ``op_1`` do not collide), and
    a name past :data:`MAX_GROUP_NAME` bytes is cut and hashed (file systems allow 255).
    """
    import hashlib

    parts = []
    for v in key.values():
        raw = str(v)
        s = re.sub(r"[^A-Za-z0-9._-]+", "_", raw) if raw != "" else "_empty_"
        s = s.strip(".") or "_"
        if raw != "" and s != raw:
            s = f"{s[:60]}-{hashlib.sha256(raw.encode('utf-8', 'surrogatepass')).hexdigest()[:8]}"
        parts.append(s)
    name = "__".join(parts)
    if len(name.encode()) > MAX_GROUP_NAME:
        digest = hashlib.sha256(name.encode()).hexdigest()[:12]
        name = f"{name[: MAX_GROUP_NAME - 13]}-{digest}"
    return name


#: Longest group file name (bytes, without ``.yaml``).
MAX_GROUP_NAME = 200


def fit_groups(task, events, *, by: Sequence[str], progress=False, **options) -> dict[str, FitResult]:
    """Fit one task per group of ``by`` values, plus ``"all"`` (every event).

    Grouping by ``operator``: events with an empty operator (fully autonomous trials: the robot's
    data, no operator involved) belong to every operator's group.

    Parameters
    ----------
    task : Task
        The skeleton task (see :func:`fit`).
    events : pyarrow.Table
        Events in the store's schema.
    by : sequence of str
        Columns to group by: ``operator``, ``condition``, ``trial_index``, ``level``, ``node``,
        ``subtask``, ``mode``, ``plan`` or ``trial_id``.
    progress : bool or Stages, default False
        Show a bar over the groups on a terminal when there are many events.
    **options
        Passed to :func:`fit` (``attribution``, ``min_n``, ...).

    Returns
    -------
    dict of str to FitResult
        ``"all"`` plus one entry per group, keyed by :func:`group_file_name`.

    Raises
    ------
    vaplan.errors.InputError
        For a column that cannot be grouped by.
    """
    pa = require("pyarrow", "data")
    pc = require("pyarrow.compute", "data")
    allowed = ("operator", "condition", "trial_index", "level", "node", "subtask", "mode", "plan", "trial_id")
    for b in by:
        if b not in allowed:
            raise InputError(f"cannot group by {b!r} (one of {', '.join(allowed)})", place="--by")
    from vaplan.data.progress import stages

    bar, owned = stages(progress, rows=events.num_rows)
    try:
        return _fit_groups(task, events, by, bar, pa, pc, options)
    finally:
        if owned:
            bar.close()


def _fit_groups(task, events, by, bar, pa, pc, options) -> dict[str, FitResult]:
    out: dict[str, FitResult] = {}
    bar.stage("fitting all events")
    out["all"] = fit(task, events, label="all", **options)
    if events.num_rows == 0:
        return out
    keys = [events.column(b).to_pylist() for b in by]
    shared = np.zeros(events.num_rows, dtype=bool)
    if "operator" in by:
        shared = np.asarray(pc.equal(events.column("operator"), ""))
    groups: dict[tuple, list[int]] = {}
    for i, k in enumerate(zip(*keys, strict=True)):
        if shared[i]:
            continue
        groups.setdefault(k, []).append(i)
    shared_idx = np.flatnonzero(shared)
    bar.stage(f"fitting {len(groups)} groups", total=len(groups))
    for k in sorted(groups, key=lambda t: tuple(str(x) for x in t)):
        idx = np.sort(np.concatenate([np.array(groups[k], dtype=np.int64), shared_idx]))
        sub = events.take(pa.array(idx))
        label = ", ".join(f"{b}={v}" for b, v in zip(by, k, strict=True))
        name = group_file_name(dict(zip(by, k, strict=True)))
        if name == "all":
            name = "all_"
        out[name] = fit(task, sub, label=label, **options)
        bar.advance()
    return out
