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

from vaplan._text import plural
from vaplan.errors import InputError, VaplanWarning, require
from vaplan.model import HOLD, RECOVERY, ROW_MODES

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.model import Task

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
    pc = require("pyarrow.compute", "data")
    if attribution not in ATTRIBUTIONS:
        raise InputError(f"unknown attribution {attribution!r} (local or thesis)", place="--attribution")
    if not 0 < level < 1:
        raise InputError(f"credible level must be in (0, 1), got {level}")
    node_ids = list(task.nodes)
    N = events.num_rows
    notes: list[str] = []
    rng = np.random.default_rng(seed)
    if N:
        node = _codes(events.column("node"), node_ids)
        mode = _codes(events.column("mode"), ROW_MODES)
        res = _codes(events.column("result"), ("success", "retry", "fault"))
        nxt = _codes(events.column("next_node"), node_ids)
        trial = np.asarray(pc.dictionary_encode(events.column("trial_id")).combine_chunks().indices).astype(np.int64)
        start = np.asarray(pc.fill_null(events.column("start"), 0.0))
        dur = np.asarray(pc.fill_null(events.column("end"), 0.0)) - start
        order = np.lexsort((np.arange(N), start, trial))
        order = order[mode[order] != ROW_MODES.index(HOLD)]  # time held is not module time
        node, mode, res, nxt, trial, dur = (a[order] for a in (node, mode, res, nxt, trial, dur))
        unknown = int((node < 0).sum())
        if unknown:
            notes.append(f"{plural(unknown, 'event')} name{'s' if unknown == 1 else ''} nodes the skeleton does not have; ignored")
    else:
        node = mode = res = nxt = trial = np.zeros(0, dtype=np.int64)
        dur = np.zeros(0)
    REC = ROW_MODES.index(RECOVERY)
    is_rec = mode == REC
    pos = np.arange(len(node))
    # recovery rows: attach to the last non-recovery row before them in the same trial
    last_exec = np.maximum.accumulate(np.where(~is_rec, pos, -1)) if len(pos) else pos
    rec_idx = np.flatnonzero(is_rec)
    prev = last_exec[rec_idx] if len(rec_idx) else rec_idx
    okrec = (prev >= 0)
    okrec[okrec] &= (trial[prev[okrec]] == trial[rec_idx[okrec]]) & (res[prev[okrec]] == 2) & (node[prev[okrec]] == node[rec_idx[okrec]])
    if len(rec_idx) and (~okrec).any():
        notes.append(f"{plural(int((~okrec).sum()), 'recovery row')} not following a fault at their node; ignored")
    rec_key = np.where(okrec, node[prev.clip(0)] * len(ROW_MODES) + mode[prev.clip(0)], -1) if len(rec_idx) else rec_idx
    rec_dur = dur[rec_idx]

    ex = ~is_rec & (node >= 0)
    node, mode, res, nxt, trial, dur = (a[ex] for a in (node, mode, res, nxt, trial, dur))
    M = len(node)
    # where each execution's trial went next (-1: the trial ended there)
    after = np.full(M, -1, dtype=np.int64)
    if M > 1:
        after[:-1] = np.where(trial[1:] == trial[:-1], node[1:], -1)
    is_fault = res == 2
    fail = res != 0  # retry or fault
    cost_w = dur.copy()
    weight = np.ones(M)  # rows that are executions
    if attribution == "local" and not retry_as_failure and M:
        same_next = np.zeros(M, dtype=bool)
        same_next[:-1] = (trial[1:] == trial[:-1]) & (node[1:] == node[:-1]) & (mode[1:] == mode[:-1])
        folded = (res == 1) & same_next  # a retry followed by its re-attempt
        # chain ids: a row starts a new chain unless the previous row is a folded retry
        starts = np.ones(M, dtype=bool)
        starts[1:] = ~folded[:-1]
        chain = np.cumsum(starts) - 1
        chain_cost = np.bincount(chain, weights=dur)
        cost_w = chain_cost[chain]
        weight = (~folded).astype(float)
    elif attribution == "thesis" and M:
        fail = fail | _charged_by_faults(trial, mode, res)
    key = node * len(ROW_MODES) + mode
    fitted_modes: list[ModeFit] = []
    new_nodes = dict(task.nodes)
    thin: list[str] = []
    unobserved: list[str] = []
    for nid, nd in task.nodes.items():
        if nd.is_goal:
            continue
        ni = node_ids.index(nid)
        new_modes = dict(nd.modes)
        for mname, md in nd.modes.items():
            kk = ni * len(ROW_MODES) + ROW_MODES.index(mname)
            sel = (key == kk) & (weight > 0)
            n = int(sel.sum())
            rsel = rec_key == kk
            rec = rec_dur[rsel] if len(rec_idx) else np.zeros(0)
            path = f"nodes.{nid}.{mname}"
            if n == 0:
                unobserved.append(path)
                ann = dict(md.annotations)
                ann.update(n=0, observed=False, source="skeleton (no executions in the data)")
                new_modes[mname] = replace(md, annotations=MappingProxyType(ann))
                fitted_modes.append(ModeFit(nid, mname, 0, False, md.cost, None, (), tuple(g.failure_cost for g in md.groups), (None,) * len(md.groups), 0))
                continue
            dest_counts = np.bincount(after[(key == kk) & is_fault] + 1, minlength=len(node_ids) + 1)
            fto, dest_ann, dest_note = _destinations(dest_counts, node_ids, md.groups[0].failure_to, level)
            costs = cost_w[sel]
            cost = float(costs.mean())
            cost_ci = _mean_ci(costs, level, n_boot, rng)
            succ_next = nxt[sel & ~fail]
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
                ng = gsucc[gi] + n_fail * share[gi]
                ks = np.array([counts[node_ids.index(o.to)] if owner[o.to] == gi else 0.0 for o in g.outcomes])
                if ng <= 0:
                    new_groups.append(replace(g, annotations=MappingProxyType({**g.annotations, "note": "no executions attributed to this group; skeleton values kept"})))
                    gfits.append(())
                    fcosts.append(g.failure_cost)
                    fcis.append(None)
                    continue
                ps = ks / ng
                lo, hi = _beta_ci(ks, np.full(len(ks), ng), level)
                ps = _floor_probs(ps)
                outs = []
                ofits = []
                for o, p, k, a, b in zip(g.outcomes, ps, ks, lo, hi, strict=True):
                    oann = {**o.annotations, "n": int(round(k)), "p_ci": [_r(a), _r(b)]}
                    if k == 0:
                        oann["note"] = f"never taken in {ng:g} executions; p set to {P_FLOOR:g} (the format needs p > 0)"
                    outs.append(replace(o, p=float(p), annotations=MappingProxyType(oann)))
                    ofits.append(OutcomeFit(o.to, float(k), float(p), (float(a), float(b))))
                gann = dict(g.annotations)
                if len(rec):
                    fc = float(rec.mean())
                    fci = _mean_ci(rec, level, n_boot, rng)
                    gann.update({"failure_cost_ci": [_r(fci[0]), _r(fci[1])], "x-failure-cost": f"measured from {plural(len(rec), 'recovery row')}"})
                else:
                    fc, fci = g.failure_cost, None
                    gann["x-failure-cost"] = "skeleton (no recovery rows)"
                if md.grouped:
                    gann["n"] = int(round(ng))
                g_to = g.failure_to
                if dest_ann:
                    g_to = fto
                    if md.grouped:  # a single-group mode keeps them on the mode (as the file writes them)
                        gann["x-failure-destinations"] = dest_ann
                        if dest_note:
                            gann["note"] = f"{gann['note']}; {dest_note}" if gann.get("note") else dest_note
                new_groups.append(replace(g, outcomes=tuple(outs), failure_cost=_r(fc, 3), failure_to=g_to,
                                          annotations=MappingProxyType(gann)))
                gfits.append(tuple(ofits))
                fcosts.append(fc)
                fcis.append(fci)
            ann = dict(md.annotations)
            ann.update(n=n, cost_ci=[_r(max(0.0, cost_ci[0]), 3), _r(cost_ci[1], 3)], observed=True,
                       source=f"measured ({attribution}{', retry as failure' if retry_as_failure else ''})")
            if n < min_n:
                thin.append(f"{path} (n={n})")
                ann["note"] = f"thin data: only {n} executions (< {min_n}); the estimates are rough"
            if dest_ann and not md.grouped:
                ann["x-failure-destinations"] = dest_ann
                if dest_note:
                    ann["note"] = f"{ann['note']}; {dest_note}" if ann.get("note") else dest_note
            new_modes[mname] = replace(md, cost=_r(cost, 3), groups=tuple(new_groups), annotations=MappingProxyType(ann))
            dests = {None if i == 0 else node_ids[i - 1]: int(k) for i, k in enumerate(dest_counts) if k > 0}
            fitted_modes.append(ModeFit(nid, mname, n, True, cost, cost_ci, tuple(gfits), tuple(fcosts), tuple(fcis),
                                        int(len(rec)), MappingProxyType(dests), fto if dests else md.groups[0].failure_to))
        new_nodes[nid] = replace(nd, modes=MappingProxyType(new_modes))
    fitted = replace(task, nodes=MappingProxyType(new_nodes))
    if label is not None:
        fitted = replace(fitted, name=f"{task.name} ({label})")
    from vaplan.model import parse_task, task_to_dict

    fitted = parse_task(task_to_dict(fitted), source=task.source or "<fit>", warn=False)
    where = f" [{label}]" if label else ""
    if unobserved:
        notes.append(f"{plural(len(unobserved), 'mode')} never observed, skeleton values kept{where}: {', '.join(unobserved)}")
    if thin:
        notes.append(f"thin data (n < {min_n}){where}: {', '.join(thin)}")
    if warn:
        for msg in notes:
            warnings.warn(msg, VaplanWarning, stacklevel=2)
    return FitResult(fitted, tuple(fitted_modes), attribution, retry_as_failure, N, tuple(notes))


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
