"""Probability predictors (thesis Sec. 7.3.1, Fig. 7.1/7.2): sensor features -> module outcome ``p``.

For every ``(node, mode)`` of the task with executions that carry ``features`` (the store's JSON
column, e.g. :class:`vaplan.rosfuse.FeatureExtractor` output) a classifier is trained on the
outcome of each execution: the class is the ``next_node`` of a ``success`` or ``"fault"``
(``retry`` rows are skipped). The predicted ``p`` of an outcome is the class probability of its
target (an outcome's target identifies it; with several groups, the first group holding the target),
floored at 1e-6 (the format needs ``p > 0``) and scaled so a group never sums above 1. Features
missing from a reading take their training mean.

Default model: ``StandardScaler + LogisticRegression``; any scikit-learn estimator with
``predict_proba`` can be passed (it is cloned per module). Calibration is measured on a held-out
fraction (``test_fraction``, shuffled with ``seed``): the Brier score of P(success) against the
observed success, the Brier score of the training base rate (the no-feature baseline), and a
10-bin reliability table (:func:`reliability_plot`).

Use with the online planner::

    pred = Predictor.fit(store, task)
    planner.update(pred.updates(features))     # features: dict[str, float]
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from vaplan._checks import check_number
from vaplan._text import plural
from vaplan.errors import InputError, require
from vaplan.model import Task

__all__ = ["Calibration", "ModulePredictor", "Predictor", "reliability_plot", "P_FLOOR"]

P_FLOOR = 1e-6
FAULT = "fault"


@dataclass(frozen=True)
class Calibration:
    """Held-out calibration of P(success) for one module: Brier score (and the base-rate baseline),
    and reliability bins ``(mean predicted, observed rate, count)``."""

    n_train: int
    n_test: int
    brier: float | None
    brier_baseline: float | None
    bins: tuple[tuple[float, float, int], ...]

    def to_dict(self) -> dict:
        return {"n_train": self.n_train, "n_test": self.n_test, "brier": self.brier,
                "brier_baseline": self.brier_baseline, "bins": [list(b) for b in self.bins]}


@dataclass(frozen=True)
class ModulePredictor:
    """The trained model of one ``(node, mode)``: feature order, imputation means, class -> path."""

    node: str
    mode: str
    features: tuple[str, ...]
    means: tuple[float, ...]
    classes: tuple[str, ...]
    paths: Mapping[str, tuple[str, ...]]  # class (target) -> outcome p paths of that target
    groups: tuple[tuple[str, ...], ...]  # outcome p paths per group (for the sum check)
    model: Any  # a fitted scikit-learn classifier (predict_proba, classes_)
    calibration: Calibration

    def vector(self, features: Mapping[str, float]) -> np.ndarray:
        x = np.array([float(features.get(f, m)) for f, m in zip(self.features, self.means, strict=True)])
        return np.where(np.isfinite(x), x, np.asarray(self.means))

    def probabilities(self, features: Mapping[str, float]) -> dict[str, float]:
        """Class probabilities (targets and ``"fault"``) for one reading."""
        proba = self.model.predict_proba(self.vector(features)[None, :])[0]
        return {str(c): float(p) for c, p in zip(self.model.classes_, proba, strict=True)}


def _default_estimator():
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    return make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))


def _bins(p: np.ndarray, y: np.ndarray, n: int = 10) -> tuple[tuple[float, float, int], ...]:
    edges = np.linspace(0, 1, n + 1)
    idx = np.clip(np.digitize(p, edges[1:-1]), 0, n - 1)
    out = []
    for b in range(n):
        m = idx == b
        if m.any():
            out.append((float(p[m].mean()), float(y[m].mean()), int(m.sum())))
    return tuple(out)


class Predictor:
    """Per-module outcome classifiers; see the module docstring."""

    def __init__(self, task: Task, modules: Mapping[tuple[str, str], ModulePredictor], notes: tuple[str, ...] = ()):
        self.task = task
        self.modules = dict(modules)
        self.notes = notes
        self._last: dict[str, float] = {}

    @classmethod
    def fit(cls, source, task: Task, *, estimator=None, test_fraction: float = 0.25, seed: int = 0,
            min_rows: int = 10, modules: list[tuple[str, str]] | None = None) -> Predictor:
        """Train from a trial store (path, URL, open store) or an event table (pyarrow).

        Parameters
        ----------
        estimator : scikit-learn estimator with ``predict_proba``, optional
            Cloned per module; default ``StandardScaler + LogisticRegression``.
        test_fraction : float
            Held out for the calibration report (0: no calibration; everything trains).
        min_rows : int
            Modules with fewer feature-carrying executions (or a single class) are skipped (noted).
        modules : list of (node, mode), optional
            Only these.
        """
        require("sklearn", "analysis")
        from sklearn.base import clone

        from vaplan.analysis._store import events_of

        check_number(test_fraction, "test_fraction", low=0, high=1, high_open=True)
        table = events_of(source)
        cols = {c: table.column(c).to_pylist() for c in ("node", "mode", "result", "next_node", "features")}
        rows: dict[tuple[str, str], list[tuple[dict, str]]] = {}
        for node, mode, res, nxt, feats in zip(*cols.values(), strict=True):
            if not feats or res == "retry" or node not in task.nodes or mode not in task.nodes[node].modes:
                continue
            f = json.loads(feats) if isinstance(feats, str) else dict(feats)
            f = {k: float(v) for k, v in f.items() if isinstance(v, int | float) and not isinstance(v, bool)}
            rows.setdefault((node, mode), []).append((f, nxt if res == "success" else FAULT))
        notes = []
        out = {}
        rng = np.random.default_rng(seed)
        est = estimator if estimator is not None else _default_estimator()
        if not hasattr(est, "predict_proba"):
            raise InputError(f"the estimator {type(est).__name__} has no predict_proba")
        for key in sorted(rows):
            if modules is not None and key not in modules:
                continue
            node, mode = key
            data = rows[key]
            labels = [y for _, y in data]
            if len(data) < min_rows or len(set(labels)) < 2:
                notes.append(f"nodes.{node}.{mode}: {len(data)} executions with features, "
                             f"{plural(len(set(labels)), 'outcome')}; no model")
                continue
            names = tuple(sorted({k for f, _ in data for k in f}))
            X = np.array([[f.get(k, math.nan) for k in names] for f, _ in data], float)
            means = np.nanmean(np.where(np.isfinite(X), X, np.nan), axis=0)
            means = np.where(np.isfinite(means), means, 0.0)
            X = np.where(np.isfinite(X), X, means)
            y = np.array(labels, dtype=object)
            order = rng.permutation(len(y))
            n_test = int(round(test_fraction * len(y)))
            test, train = order[:n_test], order[n_test:]
            if len(set(y[train])) < 2:
                train, test = order, order[:0]
            model = clone(est).fit(X[train], y[train].astype(str))
            md = task.nodes[node].modes[mode]
            paths: dict[str, list[str]] = {}
            groups = []
            base = f"nodes.{node}.{mode}"
            for gi, g in enumerate(md.groups):
                gbase = f"{base}.groups[{gi}]" if md.grouped else base
                gp = []
                for oi, o in enumerate(g.outcomes):
                    p = f"{gbase}.next[{oi}].p"
                    gp.append(p)
                    if o.to not in paths:
                        paths[o.to] = [p]
                groups.append(tuple(gp))
            cal = Calibration(len(train), len(test), None, None, ())
            if len(test):
                proba = model.predict_proba(X[test])
                fault_col = list(model.classes_).index(FAULT) if FAULT in model.classes_ else None
                p_succ = 1.0 - (proba[:, fault_col] if fault_col is not None else 0.0)
                obs = (y[test] != FAULT).astype(float)
                base_rate = float(np.mean(y[train] != FAULT))
                cal = Calibration(len(train), len(test), float(np.mean((p_succ - obs) ** 2)),
                                  float(np.mean((base_rate - obs) ** 2)), _bins(np.asarray(p_succ, float), obs))
            out[key] = ModulePredictor(node, mode, names, tuple(float(m) for m in means),
                                       tuple(str(c) for c in model.classes_),
                                       {k: tuple(v) for k, v in paths.items()}, tuple(groups), model, cal)
        if not out:
            raise InputError("no module has enough executions with features to train a predictor"
                             + (f" ({'; '.join(notes)})" if notes else ""))
        return cls(task, out, tuple(notes))

    @property
    def calibration(self) -> dict[str, Calibration]:
        """``nodes.<node>.<mode>`` -> :class:`Calibration`."""
        return {f"nodes.{n}.{m}": mp.calibration for (n, m), mp in self.modules.items()}

    def updates(self, features: Mapping[str, float], *, current=None) -> dict[str, float]:
        """``{outcome p path: predicted p}`` for every trained module, ready for
        :meth:`vaplan.analysis.OnlinePlanner.update` or :meth:`vaplan.runtime.Adaptive.update`.

        The planner and :meth:`Task.with_values` check each ``p`` of a batch in turn, so within a
        group the decreasing values come first (then every intermediate state sums to at most 1).
        "Decreasing" is relative to ``current`` (anything with ``.get(path)``: a Task or an
        OnlinePlanner); by default, to the values this predictor returned last (the task's at first).
        """
        raw = self._predict(features)
        ref = current if current is not None else self
        ordered: dict[str, float] = {}
        for mp in self.modules.values():
            for gp in mp.groups:
                items = [(p, raw[p]) for p in gp if p in raw]
                items.sort(key=lambda pv: pv[1] - float(ref.get(pv[0])))
                ordered.update(items)
        self._last.update(ordered)
        return ordered

    def get(self, path: str) -> float:
        """The value last returned for ``path`` (the task's value before any update)."""
        return self._last[path] if path in self._last else float(self.task.get(path))

    def _predict(self, features: Mapping[str, float]) -> dict[str, float]:
        out: dict[str, float] = {}
        for mp in self.modules.values():
            probs = mp.probabilities(features)
            vals = {}
            for target, paths in mp.paths.items():
                vals[paths[0]] = max(P_FLOOR, probs.get(target, 0.0))
            for gp in mp.groups:
                s = sum(vals.get(p, 0.0) for p in gp)
                if s > 1.0:
                    for p in gp:
                        if p in vals:
                            vals[p] = max(P_FLOOR, vals[p] / s * (1 - 1e-12))
            out.update(vals)
        return out

    def to_dict(self) -> dict:
        return {"modules": {f"nodes.{n}.{m}": {"features": list(mp.features), "classes": list(mp.classes),
                                               "calibration": mp.calibration.to_dict()}
                            for (n, m), mp in self.modules.items()},
                "notes": list(self.notes)}


def reliability_plot(predictor: Predictor, path) -> str:
    """Reliability diagram (observed success rate vs mean predicted P(success), per module)."""
    import os

    from vaplan.plots import pyplot

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 5.0), dpi=120)
    ax.plot([0, 1], [0, 1], "--", color="0.6", lw=1, label="perfect calibration")
    for name, cal in predictor.calibration.items():
        if cal.bins:
            xs, ys, _ = zip(*cal.bins, strict=True)
            ax.plot(xs, ys, "o-", ms=4, label=f"{name} (Brier {cal.brier:.3f}, base {cal.brier_baseline:.3f})")
    ax.set_xlabel("mean predicted P(success)")
    ax.set_ylabel("observed success rate")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_title("Predictor calibration (held-out)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    from vaplan._files import save_figure

    save_figure(fig, path)
    plt.close(fig)
    return os.fspath(path)
