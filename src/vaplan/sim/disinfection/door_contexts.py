"""What scene analysis is worth in the simulated disinfection cell, predicted and measured
(``vaplan experiment disinfection --contexts``).

The cell's task with several modes and scenes (``skeleton(modes=True)``: P1 ``autonomous`` and
``autonomous_cascade``, P6 ``assisted``; the contexts ``clear`` and ``glare``):

1. **data**, per scene: each of ``M`` simulated operators does ``N`` rounds of the Ch. 5
   experiment's eight two-mode plans (:data:`~vaplan.sim.disinfection.door_experiment.DATA_PLANS`)
   and of the two plans of :data:`EXTRA_PLANS`, which run the cascade P1 and the assisted P6 (after
   an autonomous and after a manual P4), every frame of a ``glare`` trial under
   :data:`~vaplan.sim.disinfection.door_scene.GLARE`;
2. **fit**, per scene: the two-mode plans' trials fitted to the two-mode skeleton
   (:func:`vaplan.sim.phases.fit_modules`); the extra modes fitted from their own trials, their
   rows read as the two-mode module of the same structure (``autonomous_cascade`` as ``autonomous``,
   ``assisted`` as ``manual``: the fit knows the thesis' two modes) and their numbers written to
   the extra modes; the ``clear`` fit is the task's own values, the ``glare`` fit its ``changes``
   (every parameter the two fits give differently), ``p`` the skeleton's (``DIR/fitted_contexts.yaml``);
3. **plan** (:func:`vaplan.planners.contexts`): the context-blind plan (the best single plan for the
   mixture), each scene's optimal plan, the predicted value of scene analysis; and the value
   predicted for the classifier at its measured rates (each scene's plan run in the scene the
   classifier names, the rate per true scene measured on the validation trials);
4. **validate**, ``V`` trials per operator, the same seeded trials for both policies (the layout and
   the scene, ``glare`` with the skeleton's ``p``, depend on the trial's number only): the blind plan
   (:class:`vaplan.runtime.FixedPlan`) and the context-aware policy
   (:class:`vaplan.runtime.ContextAware`, the scene classifier
   :func:`~vaplan.sim.disinfection.door_scene.classify_glare` on the trial's start frame);
5. **compare**: predicted vs measured mean cost of both, and the measured value of scene analysis
   (the mean of the paired differences, blind minus aware, with a 95 % t interval).

The start frame is rendered for both policies (its sensor noise drawn alike); the classification
itself costs no simulated time (one frame's analysis, 0.5 s a trial, is not charged).

Writes ``DIR/summary.json``, ``DIR/fitted_contexts.yaml`` and ``DIR/trials.db``.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from types import MappingProxyType

from vaplan._checks import check_int
from vaplan.errors import InputError
from vaplan.sim.disinfection.door_experiment import (
    DATA_PLANS,
    MAX_FAILURES,
    DoorBatch,
    _without_aborts,
)
from vaplan.sim.phases import ExperimentResult, mean, write_summary
from vaplan.sim.trial_runner import TrialRunner, events_of, open_run

__all__ = ["run_contexts", "ContextBatch", "EXTRA_PLANS", "RELABEL", "SUMMARY_KEYS", "paired_interval"]

_ALL = ("P1", "P2", "P3", "P4", "P5", "P6", "P7")
#: The data plans of the extra modes (subtask -> mode; unlisted subtasks autonomous): the cascade P1
#: and the assisted P6 after an autonomous P4 (node ``placement``) and after a manual one
#: (``placement_mb``).
EXTRA_PLANS = {
    "x_auto": {"P1": "autonomous_cascade", "P6": "assisted"},
    "x_manual4": {"P1": "autonomous_cascade", "P4": "manual", "P5": "manual", "P6": "assisted"},
}
#: How the extra modes' rows are read for the two-mode fit: the two-mode module of the same structure.
RELABEL = {"autonomous_cascade": "autonomous", "assisted": "manual"}
#: The keys of ``summary.json`` (and of ``--json``).
SUMMARY_KEYS = ("contexts", "blind", "aware", "value_of_scene_analysis", "classifier", "scenes", "operators",
                "trials", "validation", "seed", "timing")


def _modes_plan(extra: dict[str, str]) -> dict[str, str]:
    return {s: extra.get(s, "autonomous") for s in _ALL}


def _two_mode_plan(auto: tuple[str, ...]) -> dict[str, str]:
    return {s: "autonomous" if s in auto else "manual" for s in _ALL}


@dataclass
class ContextBatch(DoorBatch):
    """A job of the contexts experiment: :class:`~vaplan.sim.disinfection.door_experiment.DoorBatch`
    with the scene's glare and the policies of modes plans.

    Attributes
    ----------
    glare : float
        The glare of every trial of the job (a data phase's scene).
    p_glare : float or None
        Instead: each trial is a ``glare`` scene with this probability, drawn from the experiment's
        seed and the trial's number (the validation phase: the same for both policies).
    """

    glare: float = 0.0
    p_glare: float | None = None

    def scene_of(self, trial_id: str) -> str:
        """``"glare"`` or ``"clear"``: the scene of trial ``trial_id``."""
        if self.p_glare is None:
            return "glare" if self.glare > 0 else "clear"
        from vaplan.sim.seeds import seed_of

        key = trial_id.split("-", 1)[1] if self.paired else trial_id
        u = (seed_of(self.seed, "scene", key) % 2**32) / 2**32
        return "glare" if u < self.p_glare else "clear"

    def provider(self, task):
        from vaplan.sim.disinfection.door_scene import GLARE

        mods = super().provider(task)
        mods.glare_of = lambda tid: GLARE if self.scene_of(tid) == "glare" else 0.0
        self._mods = mods
        return mods

    def policy(self, task):
        kind, value = self.spec
        self._policy = self._fit = None
        if kind == "modes":
            from vaplan.runtime import FixedPlan

            self._policy = FixedPlan(dict(value))
        elif kind == "aware":
            from vaplan.runtime import ContextAware
            from vaplan.sim.disinfection.door_scene import classify_glare, washed_out_fraction

            mods = self._mods
            def observe(ex):
                return washed_out_fraction(mods.start_frame(ex.trial_id))

            self._policy = ContextAware(classify_glare, observe=observe, plans={c: dict(p) for c, p in value})
        else:
            return super().policy(task)
        return self._policy

    def before_trial(self, provider, trial):
        if self.p_glare is not None:
            provider.start_frame(trial[0])  # both policies: the same sensor noise drawn

    def result(self, provider, trial, run, events):
        from vaplan.sim.disinfection.door_scene import classify_glare, washed_out_fraction

        out = super().result(provider, trial, run, events)
        out["scene"] = self.scene_of(trial[0])
        if self.p_glare is not None:
            x = washed_out_fraction(provider.start_frame(trial[0]))
            out.update(washed_out=x, classified=classify_glare(x))
        pol = self._policy
        if pol is not None and getattr(pol, "context", None) is not None:
            out.update(modes=dict(pol.plans[pol.context]), named=pol.context)
        elif self.spec[0] == "modes":
            out["modes"] = dict(self.spec[1])
        return out


def paired_interval(a: list[float], b: list[float], *, level: float = 0.95) -> dict:
    """The mean of the paired differences ``a - b`` and its ``level`` t interval.

    Parameters
    ----------
    a, b : list of float
        Paired samples of the same length.
    level : float, default 0.95

    Returns
    -------
    dict
        ``mean``, ``stderr``, ``ci`` (``[low, high]``; None below two pairs) and ``n``.

    Examples
    --------
    >>> round(paired_interval([3.0, 5.0, 4.0], [1.0, 2.0, 2.0])["mean"], 9)
    2.333333333
    """
    if len(a) != len(b):
        raise ValueError(f"paired samples of different lengths: {len(a)} and {len(b)}")
    d = [x - y for x, y in zip(a, b, strict=True)]
    n = len(d)
    if n == 0:
        return {"mean": None, "stderr": None, "ci": None, "n": 0}
    m = math.fsum(d) / n
    if n < 2:
        return {"mean": m, "stderr": None, "ci": None, "n": n}
    from scipy import stats

    se = math.sqrt(math.fsum((x - m) ** 2 for x in d) / (n - 1) / n)
    h = float(stats.t.ppf(0.5 + level / 2, n - 1)) * se
    return {"mean": m, "stderr": se, "ci": [m - h, m + h], "n": n}


def _stderr(xs: list[float]) -> float | None:
    n = len(xs)
    if n < 2:
        return None
    m = math.fsum(xs) / n
    return math.sqrt(math.fsum((x - m) ** 2 for x in xs) / (n - 1) / n)


def _relabelled(journal, prefix: str, results: list[dict]):
    """The journal's events of the trials ``prefix``, the extra modes' rows read as the two-mode
    module of the same structure, as the trial store's table (the store keeps the thesis' modes
    only, so the rows are read from the run's journal), aborted trials cut as in the Ch. 5 fit."""
    from vaplan.data import COLUMNS, open_store

    rows = [{c: (RELABEL.get(e[c], e[c]) if c == "mode" else e.get(c)) for c in COLUMNS if c in e}
            for e in journal.events() if str(e["trial_id"]).startswith(prefix)]
    st = open_store("sqlite://")
    try:
        st.add_events(rows, source=prefix)
        return _without_aborts(st.events(), results)
    finally:
        st.close()


def _scene_task(skeleton2, modes_sk, events_two, events_extra_two):
    """One scene's fitted modes task: the two-mode fit, with each extra mode the fitted module it
    was read as in its own trials' fit."""
    from vaplan.sim.phases import fit_modules

    fitted, pooled, _ = fit_modules(skeleton2, events_two)
    extra, pooled_x, _ = fit_modules(skeleton2, events_extra_two)
    nodes = dict(fitted.nodes)
    n = {}
    for nid, node in modes_sk.nodes.items():
        add = {m: extra.nodes[nid].modes[RELABEL[m]] for m in node.modes if m in RELABEL}
        if add:
            nodes[nid] = replace(nodes[nid], modes=MappingProxyType({**nodes[nid].modes, **add}))
    for (sub, m), v in pooled.items():
        n[f"{sub}/{m}"] = v["n"]
    for (sub, m), v in pooled_x.items():
        for mode, as_mode in RELABEL.items():
            if as_mode == m and any(modes_sk.nodes[nid].subtask == sub and mode in modes_sk.nodes[nid].modes
                                    for nid in modes_sk.nodes):
                n[f"{sub}/{mode}"] = v["n"]
    task = replace(fitted, nodes=MappingProxyType(nodes), modes=modes_sk.modes, name=modes_sk.name)
    return task, n


def _with_contexts(clear, glare, contexts):
    """``clear``'s task with the scenes ``contexts`` (name -> p) and ``glare``'s values as the
    ``glare`` scene's changes (parameters of the same path; a path only one fit has is left out)."""
    import re

    from vaplan.model import Context

    base = dict(clear.parameters())
    theirs = dict(glare.parameters())
    changes = {path: v for path, v in theirs.items() if path in base and base[path] != v}
    group = re.compile(r"^(.*)\.next\[\d+\]\.p$")
    moved = {m.group(1) for path in changes if (m := group.match(path))}
    for path, v in theirs.items():  # a group's p move together: its sum stays the glare fit's
        m = group.match(path)
        if m and m.group(1) in moved and path in base:
            changes[path] = v
    ctx = {name: Context(p, MappingProxyType(changes if name == "glare" else {})) for name, p in contexts.items()}
    return replace(clear, contexts=MappingProxyType(ctx))


def _predicted_at_rates(task, plans: dict[str, dict], rates: dict[str, dict[str, float]]) -> float | None:
    """The expected cost of running the plan of the scene the classifier names, at its measured
    rates ``rates[true][named]``."""
    import vaplan
    from vaplan.model import in_context

    total = 0.0
    for name, ctx in task.contexts.items():
        t = in_context(task, name)
        row = rates.get(name)
        if not row:
            return None
        for named, r in row.items():
            if r > 0:
                total += ctx.p * r * vaplan.expected_cost(t, modes=plans[named]).expected_cost
    return total


def run_contexts(*, operators: int = 1, trials: int = 1, validation: int = 4, out: str | os.PathLike,
                 operator_set: str = "average", seed: int = 0, workers: int | None = None, scenes: str = "random",
                 max_failures: int = MAX_FAILURES,
                 progress: Callable[[str, int, int], None] | None = None) -> ExperimentResult:
    """Run the contexts experiment (see the module docstring).

    Parameters
    ----------
    operators : int, default 1
        Simulated operators M >= 1.
    trials : int, default 1
        N >= 1 rounds of each data plan per operator and scene.
    validation : int, default 4
        V >= 1 validation trials per operator and policy.
    out : path
        Output directory (created).
    operator_set : "average" | "low"
        The simulated operators.
    seed : int, default 0
    workers : int, optional
        Worker processes (default min(2, CPUs)).
    scenes : "random" | "easy"
        The layouts (``easy``: quick runs, tests).
    max_failures : int
        Failure transitions per trial before it is aborted.
    progress : callable, optional
        ``progress(label, done, total)``.

    Returns
    -------
    ExperimentResult
        ``summary`` has :data:`SUMMARY_KEYS`.
    """
    import vaplan
    from vaplan.planners import contexts as plan_contexts
    from vaplan.sim.disinfection import skeleton
    from vaplan.sim.disinfection.door_operators import OPERATOR_SETS
    from vaplan.sim.disinfection.door_scene import (
        CLIP_LEVEL,
        GLARE,
        GLARE_THRESHOLD,
        SATURATED_LEVEL,
    )

    operators = check_int(operators, "operators", low=1, place="--operators")
    trials = check_int(trials, "trials", low=1, place="--trials")
    validation = check_int(validation, "validation", low=1, place="--validation")
    workers = check_int(workers, "workers", low=1, allow_none=True, place="--workers")
    max_failures = check_int(max_failures, "max_failures", low=0, place="max_failures")
    if operator_set not in OPERATOR_SETS:
        raise InputError(f"unknown operator set {operator_set!r}; expected average or low", place="--operator-set")
    if scenes not in ("random", "easy"):
        raise InputError(f"unknown scenes {scenes!r}; expected random or easy", place="scenes")
    sk2, sk = skeleton(), skeleton(modes=True)
    p_scene = {name: c.p for name, c in sk.contexts.items()}
    out, rec = open_run(out)
    t_start = time.perf_counter()
    store = rec.forward
    workers = workers if workers is not None else max(1, min(2, os.cpu_count() or 1))
    batch = ContextBatch(seed=seed, operators=operators, operator_set=operator_set, scenes=scenes,
                         max_failures=max_failures)
    runner = TrialRunner(rec, batch=batch, workers=workers, progress=progress, chunk=4)
    ops = [f"op{i + 1}" for i in range(operators)]

    def ids(name, n):
        return [(f"{name}-{op}-{k:03d}", op, k) for k in range(1, n + 1) for op in ops]

    fitted, module_n, data_results = {}, {}, {}
    for scene in p_scene:
        g = GLARE if scene == "glare" else 0.0
        res = []
        for name, auto in DATA_PLANS.items():
            res += runner.run(f"{scene} data {name}", sk, ("modes", _two_mode_plan(auto)),
                              ids(f"{scene}2m-{name}", trials), glare=g)
        res_x = []
        for name, extra in EXTRA_PLANS.items():
            res_x += runner.run(f"{scene} data {name}", sk, ("modes", _modes_plan(extra)),
                                ids(f"{scene}xm-{name}", trials), glare=g)
        ev2 = _without_aborts(events_of(store, f"{scene}2m-"), res)
        evx = _relabelled(rec, f"{scene}xm-", res_x)
        fitted[scene], module_n[scene] = _scene_task(sk2, sk, ev2, evx)
        data_results[scene] = res + res_x
    task = _with_contexts(fitted["clear"], fitted["glare"], p_scene)
    vaplan.write_task(task, os.path.join(out, "fitted_contexts.yaml"),
                      header=f"Fitted from the simulated disinfection cell per scene, M={operators}, N={trials}")
    pred = plan_contexts(task)
    plans = {c.name: dict(c.modes) for c in pred.contexts}
    blind = dict(pred.blind.modes)
    val_ids = ids("val", validation)
    opts = {"p_glare": p_scene["glare"], "paired": True}
    got = {"blind": runner.run("validation blind", task, ("modes", blind), [(f"vb-{t}", o, k) for t, o, k in val_ids],
                               **opts),
           "aware": runner.run("validation context-aware", task, ("aware", tuple(plans.items())),
                               [(f"va-{t}", o, k) for t, o, k in val_ids], **opts)}
    summary = _summary(task, pred, plans, blind, got, fitted=fitted)
    named = [(r["scene"], r["classified"]) for r in got["aware"]]
    summary["classifier"] = {
        "feature": "washed_out_fraction", "saturated_level": SATURATED_LEVEL, "clip_level": CLIP_LEVEL,
        "threshold": GLARE_THRESHOLD, "glare": GLARE,
        "accuracy": sum(a == b for a, b in named) / len(named) if named else None,
        "confusion": {s: {c: sum(1 for a, b in named if a == s and b == c) for c in p_scene} for s in p_scene},
    }
    summary.update(module_n=module_n, scenes=scenes, operators=operators, trials=trials, validation=validation,
                   seed=seed, operator_set=operator_set,
                   data_trials={s: {"n": len(rs), "aborted": sum(r["result"] != "success" for r in rs)}
                                for s, rs in data_results.items()})
    wall = runner.wall
    summary["timing"] = {"wall_seconds": time.perf_counter() - t_start, "worker_seconds": wall,
                         "task_seconds": runner.task_seconds, "physics_seconds": runner.sim_seconds,
                         "real_time_factor": runner.task_seconds / wall if wall > 0 else None,
                         "frames": runner.frames, "workers": workers}
    write_summary(summary, out)
    rec.close()
    if store is not None and hasattr(store, "close"):
        store.close()
    return ExperimentResult(summary, out, summary["timing"]["wall_seconds"], runner.sim_seconds)


def _summary(task, pred, plans, blind, got, *, fitted) -> dict:
    """The predicted and measured numbers of both policies and the value of scene analysis."""
    from vaplan.engine import json_number

    rows = got["aware"]
    scenes = list(task.contexts)
    rates = {}
    for s in scenes:
        mine = [r for r in rows if r["scene"] == s]
        if mine:
            rates[s] = {c: sum(r["classified"] == c for r in mine) / len(mine) for c in scenes}
    at_rates = _predicted_at_rates(task, plans, rates) if len(rates) == len(scenes) else None
    cost_b = [r["cost"] for r in got["blind"]]
    cost_a = [r["cost"] for r in got["aware"]]
    value = paired_interval(cost_b, cost_a)

    def measured(rs):
        per = {s: mean([r["cost"] for r in rs if r["scene"] == s]) for s in scenes}
        return {"measured": mean([r["cost"] for r in rs]), "stderr": _stderr([r["cost"] for r in rs]), "n": len(rs),
                "aborted": sum(r["result"] != "success" for r in rs), "measured_per_scene": per,
                "n_per_scene": {s: sum(r["scene"] == s for r in rs) for s in scenes}}

    import vaplan
    from vaplan.model import in_context

    blind_per = {s: json_number(vaplan.expected_cost(in_context(task, s), modes=blind).expected_cost) for s in scenes}
    return {
        "contexts": [{"name": c.name, "p": c.p, "modes": dict(c.modes), "expected_cost": json_number(c.expected_cost)}
                     for c in pred.contexts],
        "blind": {"modes": blind, "predicted": json_number(pred.blind.expected_cost), "predicted_per_scene": blind_per,
                  **measured(got["blind"])},
        "aware": {"plans": plans, "predicted": json_number(pred.aware_expected_cost),
                  "predicted_at_classifier": json_number(at_rates) if at_rates is not None else None,
                  **measured(got["aware"])},
        "value_of_scene_analysis": {
            "predicted": json_number(pred.value_of_scene_analysis),
            "predicted_at_classifier": (json_number(pred.blind.expected_cost - at_rates)
                                        if at_rates is not None else None),
            "measured": value["mean"], "stderr": value["stderr"], "ci95": value["ci"], "n": value["n"]},
        "validation_trials": {k: v for k, v in got.items()},
    }


_LETTER = {"manual": "m", "assisted": "s", "autonomous": "a", "autonomous_cascade": "c"}


def _plan_text(modes: dict[str, str]) -> str:
    return " ".join(f"{s}{_LETTER.get(m, m)}" for s, m in sorted(modes.items()))


def contexts_table(summary: dict) -> str:
    """The contexts experiment's summary as text: the value of scene analysis, then per policy its
    plan, predicted and measured cost (a letter per mode: m manual, s assisted, a autonomous,
    c autonomous_cascade).

    Parameters
    ----------
    summary : dict
        :func:`run_contexts`'s summary.

    Returns
    -------
    str
    """
    def num(x, fmt="{:.1f}"):
        return "n/a" if x is None else fmt.format(x)

    v = summary["value_of_scene_analysis"]
    ci = v.get("ci95")
    cl = summary["classifier"]
    lines = [f"disinfection --contexts: value of scene analysis predicted {num(v['predicted'])} s per trial "
             f"({num(v['predicted_at_classifier'])} at the classifier's rates), measured {num(v['measured'])} s "
             f"(95% CI {'n/a' if not ci else f'{ci[0]:.1f} to {ci[1]:.1f}'}, {v['n']} paired trials)",
             f"{'policy':<14} {'predicted':>10} {'measured':>10} {'stderr':>8} {'n':>4} {'aborted':>8}  plan"]
    b, a = summary["blind"], summary["aware"]
    lines.append(f"{'blind':<14} {num(b['predicted']):>10} {num(b['measured']):>10} {num(b['stderr']):>8} "
                 f"{b['n']:>4} {b['aborted']:>8}  {_plan_text(b['modes'])}")
    lines.append(f"{'context-aware':<14} {num(a['predicted']):>10} {num(a['measured']):>10} {num(a['stderr']):>8} "
                 f"{a['n']:>4} {a['aborted']:>8}  "
                 + "; ".join(f"{c}: {_plan_text(p)}" for c, p in a["plans"].items()))
    lines.append(f"classifier: washed-out fraction >= {cl['threshold']:g} is glare; right on "
                 f"{num(cl['accuracy'], '{:.2f}')} of the validation trials")
    lines.append("modes: m manual, s assisted, a autonomous, c autonomous_cascade")
    return "\n".join(lines)
