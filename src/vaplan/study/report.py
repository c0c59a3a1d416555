"""``vaplan study report``: what goes into the paper, from the study's ledger and store.

:func:`study_numbers` computes every number (also written as ``DIR/report.json``);
:func:`write_report` writes ``DIR/report.html``, ``DIR/trials.csv`` / ``DIR/trials.parquet`` (one
row per done trial: :data:`TRIAL_COLUMNS`), ``DIR/answers.csv`` / ``DIR/answers.parquet`` (one
row per questionnaire item answered), the data dictionary ``DIR/trials.md`` and, when a PDF engine
is found (:func:`pdf_engine`: WeasyPrint, wkhtmltopdf or a headless Chromium/Chrome), ``DIR/report.pdf``.

The sections:

- **modules** (Table 5.1 / 6.2 layout), pooled and per operator: per subtask and mode the data
  phase's executions ``n``, the fitted success probability with its 95 % Wilson interval, and the
  fitted time with a 95 % normal interval (half-width ``1.96 sd / sqrt(n)`` of the executions'
  durations);
- **learning**: per operator and data round, the mean data-trial time and the mean manual
  execution time (the thesis' reason for three trials);
- **levels** (Table 5.2 / 6.3 layout): per validation level the predicted E(start) of the fit that
  priced it against the measured mean trial cost, n, standard error, and the average error
  ``mean((measured - predicted) / measured)`` (:func:`vaplan.data.compare`);
- **operators**: each operator's own fit, its optimal level, and a *low performer*: an operator
  whose optimal level differs from the pooled one, with ``E`` = the operator's expected cost under
  the pooled optimum's plan minus under their own optimum (what the pooled plan costs them);
- **diagnostics**: Eq. 3.36 (Table 5.5) and Eq. 3.44/3.45 (Table 5.6) on the pooled fit with the
  operators' spread (:func:`vaplan.analysis.diagnostics.diagnostics`);
- **workload**: raw TLX and each subscale per level (mean, sd, n), and the Likert items;
- **session**: per operator the trials' time (the task's clock: what a pilot predicts) and the
  wall time of the attempts, per phase and in all;
- **power**: per pair of adjacent validation levels, the predicted difference, the measured
  spread and n per level, the power of a two-sided two-sample test at alpha 0.05 (normal
  approximation: ``Phi(|d| / se - 1.96) + Phi(-|d| / se - 1.96)``, ``se = sqrt(s1^2/n1 + s2^2/n2)``)
  and the n per level that gives 80 % (the first n from ``(1.96 + 0.8416)^2 (s1^2 + s2^2) / d^2`` at which
  that power reaches 0.8).
"""

from __future__ import annotations

import html
import json
import math
import os
import shutil
import statistics
import subprocess
from typing import Any

__all__ = ["TRIAL_COLUMNS", "ANSWER_COLUMNS", "study_numbers", "write_report", "power", "n_for_power",
           "wilson", "pdf_engine"]

#: The columns of ``trials.csv`` / ``trials.parquet``, in order.
TRIAL_COLUMNS = ("operator", "phase", "plan", "level", "trial_index", "cost", "outcome", "condition")
#: The columns of ``answers.csv`` / ``answers.parquet``.
ANSWER_COLUMNS = ("operator", "block", "level", "form", "item", "value", "condition")
_Z = 1.959963984540054
_Z80 = 0.8416212335729143

_DICTIONARY = """# trials.csv / trials.parquet: the study's trials

One row per trial that ran to its end (an attempt cut short is not a row; the ledger
`study.db` keeps it, marked `interrupted`). Read with R (`read.csv("trials.csv")`,
`arrow::read_parquet("trials.parquet")`) or pandas (`pandas.read_csv`, `pandas.read_parquet`).

| column | type | meaning |
|---|---|---|
| `operator` | text | the operator's pseudonymous id (`study.yaml` `operators`) |
| `phase` | text | `training` (not fitted), `data` (fitted) or `validation` |
| `plan` | text | the plan's name (`study.yaml` `plans`); `level<k>` in validation |
| `level` | integer, empty outside validation | the VAP+ level run (Alg. 3.1) |
| `trial_index` | integer | the trial's number of its plan or level for the operator in the phase (the data round; 1..trials of a level; 1..K in training) |
| `cost` | number | the trial's cost in the task's units ({units}): its executions' time plus the failure costs the task charges |
| `outcome` | text | `success` (the goal), `fault` (a terminal fault) or `aborted` (a per-trial cap) |
| `condition` | text | the condition the trial ran under (`study.yaml` `condition`, or one of its `conditions`) |

# answers.csv / answers.parquet: the questionnaires

| column | type | meaning |
|---|---|---|
| `operator` | text | the operator's id |
| `block` | text | the block the form followed (`validation-level<k>`, `data-r<k>`, `training`; `<condition>:` before it when the study has several conditions) |
| `level` | integer, empty outside validation | the level of that block |
| `form` | text | `nasa-tlx` or `likert` |
| `item` | text | a NASA-TLX subscale (`mental`, `physical`, `temporal`, `performance`, `effort`, `frustration`; 0..100, higher is more workload) or `raw_tlx` (their mean), or a Likert item's id (1..scale) |
| `value` | number | the answer |
| `condition` | text | the condition of that block |

The events of every trial (one row per module execution) are in `trials.db` (`vaplan trials export`).
"""


def wilson(k: float, n: int) -> tuple[float | None, float | None]:
    """The 95 % Wilson interval of ``k`` successes in ``n``.

    Parameters
    ----------
    k : float
        Successes (a fitted probability times ``n``).
    n : int
        Trials.

    Returns
    -------
    tuple of (float or None, float or None)

    Examples
    --------
    >>> [round(x, 3) for x in wilson(8, 10)]
    [0.49, 0.943]
    """
    if n <= 0:
        return None, None
    p = k / n
    den = 1 + _Z**2 / n
    mid = (p + _Z**2 / (2 * n)) / den
    half = _Z * math.sqrt(p * (1 - p) / n + _Z**2 / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def power(d: float, s1: float, s2: float, n1: int, n2: int) -> float | None:
    """Power of a two-sided two-sample test at alpha 0.05 to detect a difference ``d`` (normal
    approximation).

    Parameters
    ----------
    d : float
        The difference to detect.
    s1, s2 : float
        The standard deviations.
    n1, n2 : int
        The samples' sizes.

    Returns
    -------
    float or None
        None without spread or samples.

    Examples
    --------
    >>> round(power(10.0, 10.0, 10.0, 16, 16), 3)
    0.807
    """
    if n1 < 1 or n2 < 1:
        return None
    se = math.sqrt(s1 * s1 / n1 + s2 * s2 / n2)
    if se == 0:
        return None if d == 0 else 1.0
    nd = statistics.NormalDist()
    return nd.cdf(abs(d) / se - _Z) + nd.cdf(-abs(d) / se - _Z)


def n_for_power(d: float, s1: float, s2: float, target: float = 0.8) -> int | None:
    """The n per group at which :func:`power` reaches ``target`` (80 %).

    Parameters
    ----------
    d : float
    s1, s2 : float
    target : float, default 0.8

    Returns
    -------
    int or None
        None when ``d`` is 0.

    Examples
    --------
    >>> n_for_power(10.0, 10.0, 10.0)
    16
    """
    if d == 0:
        return None
    zb = statistics.NormalDist().inv_cdf(target)
    n = max(2, math.ceil((_Z + zb) ** 2 * (s1 * s1 + s2 * s2) / (d * d)))
    # the closed form leaves out the far tail: step to the first n whose power reaches the target
    while n > 2 and (power(d, s1, s2, n - 1, n - 1) or 0.0) >= target:
        n -= 1
    while (power(d, s1, s2, n, n) or 0.0) < target:
        n += 1
    return n


def _sd(xs: list[float]) -> float | None:
    return statistics.stdev(xs) if len(xs) > 1 else None


def _mean(xs) -> float | None:
    xs = list(xs)
    return sum(xs) / len(xs) if xs else None


def _module_rows(task, events, fitted_pooled: dict) -> list[dict]:
    """Table 5.1 / 6.2 rows: per subtask and mode n, p (Wilson CI), time (normal CI)."""
    durs: dict[tuple[str, str], list[float]] = {}
    for e in events.to_pylist():
        if e["mode"] in ("autonomous", "manual") and e["result"] != "retry" and e["subtask"]:
            durs.setdefault((e["subtask"], e["mode"]), []).append(float(e["end"] - e["start"]))
    rows = []
    for s in task.switchable:
        for m in ("autonomous", "manual"):
            got = fitted_pooled.get((s, m))
            if got is None:
                rows.append({"subtask": s, "mode": m, "n": 0, "success": None, "success_ci": [None, None],
                             "time": None, "time_ci": [None, None]})
                continue
            n = int(got["n"])
            lo, hi = wilson(round(got["p"] * n), n)  # the fit keeps p off 0 (1e-6): the count is whole
            sd = _sd(durs.get((s, m), []))
            half = None if sd is None else _Z * sd / math.sqrt(n)
            rows.append({"subtask": s, "mode": m, "n": n, "success": got["p"], "success_ci": [lo, hi],
                         "time": got["cost"], "time_ci": [None, None] if half is None else
                         [got["cost"] - half, got["cost"] + half]})
    return rows


def study_numbers(study) -> dict:
    """Every number of the report (see the module docstring), JSON-able. With several conditions:
    ``trials``, ``answers`` and the progress over every condition, and ``by_condition`` (condition ->
    the numbers of that condition's trials alone, fitted apart).

    Parameters
    ----------
    study : Study

    Returns
    -------
    dict
    """
    proto = study.protocol
    if len(proto.conditions) == 1:
        return _numbers(study, None)
    parts = {c: _numbers(study, c) for c in proto.conditions}
    trials = sorted((t for n in parts.values() for t in n["trials"]),
                    key=lambda t: (proto.operators.index(t["operator"]), t["seq"]))
    return {"task": proto.task.name, "units": proto.task.units, "cell": proto.cell,
            "condition": ", ".join(proto.conditions), "conditions": list(proto.conditions), "fit_rule": proto.fit,
            "operators": list(proto.operators), "status": study.status(),
            "interrupted": sum(a["state"] == "interrupted" for a in study.attempts()),
            "trials": trials, "answers": [a for n in parts.values() for a in n["answers"]], "by_condition": parts}


def _numbers(study, condition: str | None) -> dict:
    """The report's numbers of ``condition``'s trials (None: every trial; a one-condition study)."""
    import vaplan
    from vaplan.data import compare
    from vaplan.sim.phases import fit_modules

    proto = study.protocol
    task = proto.task
    done = study.done()
    atts = [a for a in study.attempts() if a["state"] == "done" and (condition is None or a["condition"] == condition)]
    by_op = {op: [a for a in atts if a["operator"] == op] for op in proto.operators}
    trials = [{"operator": a["operator"], "phase": a["phase"], "plan": a["plan"], "level": a["level"],
               "trial_index": a["trial_index"], "cost": a["cost"], "outcome": a["outcome"],
               "condition": a["condition"], "seq": a["seq"]} for a in sorted(atts, key=lambda a: (proto.operators.index(a["operator"]),
                                                                                 a["seq"]))]
    out: dict[str, Any] = {"task": task.name, "units": task.units, "cell": proto.cell,
                           "condition": condition or proto.condition,
                           "fit_rule": proto.fit, "operators": list(proto.operators), "status": study.status(),
                           "interrupted": sum(a["state"] == "interrupted" for a in study.attempts()),
                           "trials": trials}
    data_ev = study.data_events(None, condition)
    # modules, pooled and per operator (Table 5.1 / 6.2)
    fits: dict[str, Any] = {}
    modules: dict[str, list] = {}
    if data_ev.num_rows:
        fitted, pooled, _ = fit_modules(task, data_ev)
        fits["pooled"] = fitted
        modules["pooled"] = _module_rows(task, data_ev, pooled)
    for op in proto.operators:
        ev = study.data_events([op], condition)
        if ev.num_rows:
            f, pooled, _ = fit_modules(task, ev)
            fits[op] = f
            modules[op] = _module_rows(task, ev, pooled)
    out["modules"] = modules
    # learning curves across data rounds
    learning: dict[str, list] = {}
    rows = data_ev.to_pylist()
    run_of = {d["run_id"]: tid for tid, d in done.items()}
    slot_of = {s.trial_id: s for ss in study.slots.values() for s in ss}
    for op in proto.operators:
        rounds = sorted({a["trial_index"] for a in by_op[op] if a["phase"] == "data"})
        pts = []
        for r in rounds:
            costs = [a["cost"] for a in by_op[op] if a["phase"] == "data" and a["trial_index"] == r]
            man = [e["end"] - e["start"] for e in rows if e["operator"] == op and e["mode"] == "manual"
                   and slot_of[run_of[e["trial_id"]]].trial_index == r]
            pts.append({"round": r, "trials": len(costs), "mean_cost": _mean(costs), "mean_manual_time": _mean(man)})
        learning[op] = pts
    out["learning"] = learning
    # the levels: predicted (by the fit that priced them) against measured (Table 5.2 / 6.3)
    levels: dict[str, Any] = {}
    val_ev = study.events(phase="validation", condition=condition)
    fit_doc = study.fit_section(condition) or {}
    loaded: dict[str, Any] = {}  # a fitted task file read once (with the pooled rule every operator's is one)

    def fitted_task(name: str):
        if name not in loaded:
            loaded[name] = vaplan.load_task(study.path(name))
        return loaded[name]

    if val_ev.num_rows:
        if fit_doc.get("pooled"):
            levels["pooled"] = compare(fitted_task(fit_doc["pooled"]["task"]), val_ev).to_dict()
        for op in proto.operators:
            f = study.fit_for(op, condition)
            ev = study.events(phase="validation", operators=[op], condition=condition)
            if f is not None and ev.num_rows:
                levels[op] = compare(fitted_task(f["task"]), ev).to_dict()
    out["levels"] = levels
    # per-operator optimum and low performers
    ops_out = []
    pooled_fit = fits.get("pooled")
    pooled_opt = None
    if pooled_fit is not None:
        lad = vaplan.levels(pooled_fit)
        pooled_opt = lad.levels[lad.optimal_level]
        out["pooled_optimum"] = {"level": lad.optimal_level, "autonomous": list(pooled_opt.autonomous),
                                 "expected_cost": pooled_opt.expected_cost}
    for op in proto.operators:
        f = fits.get(op)
        if f is None:
            continue
        lad = vaplan.levels(f)
        own = lad.levels[lad.optimal_level]
        row: dict[str, Any] = {"operator": op, "optimal_level": lad.optimal_level, "autonomous": list(own.autonomous),
                               "expected_cost": own.expected_cost, "low_performer": None, "E": None}
        if pooled_opt is not None:
            under = vaplan.expected_cost(f, pooled_opt.autonomous).expected_cost
            row["under_pooled_plan"] = under
            row["low_performer"] = lad.optimal_level != out["pooled_optimum"]["level"]
            row["E"] = under - own.expected_cost
        ops_out.append(row)
    out["per_operator"] = ops_out
    # diagnostics (Tables 5.5 / 5.6)
    if pooled_fit is not None:
        from vaplan.analysis.diagnostics import diagnostics
        from vaplan.errors import VaplanError

        try:
            out["diagnostics"] = diagnostics(pooled_fit, store=data_ev).to_dict()
        except (VaplanError, ValueError) as exc:
            out["diagnostics"] = {"error": str(exc)}
    # workload
    level_of = {s.block: s.level for ss in study.slots.values() for s in ss}
    cond_of = {s.block: s.condition for ss in study.slots.values() for s in ss}
    answers = [a for a in study.answers() if condition is None or cond_of.get(a["block"]) == condition]
    out["answers"] = [{"operator": a["operator"], "block": a["block"], "level": level_of.get(a["block"]),
                       "condition": cond_of.get(a["block"]) or proto.condition,
                       "form": a["form"], "item": a["item"], "value": a["value"]} for a in answers]
    work: dict[str, dict] = {}
    for a in out["answers"]:
        key = "-" if a["level"] is None else str(a["level"])
        work.setdefault(key, {}).setdefault(f"{a['form']}:{a['item']}", []).append(a["value"])
    out["workload"] = {k: {item: {"mean": _mean(v), "sd": _sd(v), "n": len(v)} for item, v in sorted(d.items())}
                       for k, d in sorted(work.items())}
    # session length
    sess: dict[str, dict[str, Any]] = {}
    for op in proto.operators:
        per: dict[str, dict[str, float]] = {}
        for ph in proto.phases:
            aa = [a for a in by_op[op] if a["phase"] == ph.name]
            per[ph.name] = {"trials": len(aa), "trial_time": sum(a["cost"] for a in aa),
                            "wall": sum((a["ended"] or 0) - (a["started"] or 0) for a in aa)}
        sess[op] = {"phases": per, "trial_time": sum(p["trial_time"] for p in per.values()),
                    "wall": sum(p["wall"] for p in per.values())}
    tt: list[float] = [float(s["trial_time"]) for s in sess.values()]
    out["session"] = {"operators": sess, "mean_trial_time": _mean(tt), "max_trial_time": max(tt) if tt else None,
                      "min_trial_time": min(tt) if tt else None}
    # power per adjacent level pair
    val = proto.phase("validation")
    pw = []
    # the predicted differences: the fit that priced the levels when it is pooled, else the
    # report's own pooled fit of the data phase
    pred_doc = fit_doc.get("pooled")
    if pred_doc is None and pooled_fit is not None:
        pred_doc = {"levels": [{"expected_cost": lv.expected_cost} for lv in vaplan.levels(pooled_fit).levels]}
    if val is not None and pred_doc is not None:
        lv = sorted(val.items)
        for a, b in zip(lv, lv[1:], strict=False):
            ca = [t["cost"] for t in trials if t["phase"] == "validation" and t["level"] == a]
            cb = [t["cost"] for t in trials if t["phase"] == "validation" and t["level"] == b]
            d = pred_doc["levels"][b]["expected_cost"] - pred_doc["levels"][a]["expected_cost"]
            sa, sb = _sd(ca), _sd(cb)
            row = {"levels": [a, b], "predicted_difference": d, "n": [len(ca), len(cb)], "sd": [sa, sb],
                   "power": None, "n_for_80": None}
            if sa is not None and sb is not None and math.isfinite(d):
                row["power"] = power(d, sa, sb, len(ca), len(cb))
                row["n_for_80"] = n_for_power(d, sa, sb)
            pw.append(row)
    out["power"] = pw
    return out


def _f(x, d: int = 4) -> str:
    if x is None:
        return "&ndash;"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return "&infin;" if math.isinf(x) else f"{x:.{d}g}"
    return html.escape(str(x))


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:+.1f}%"


def _ci(lo, hi) -> str:
    return "&ndash;" if lo is None else f"[{lo:.3g}, {hi:.3g}]"


def _table(head, rows, caption: str) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><caption>{html.escape(caption)}</caption><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def render_html(n: dict) -> str:
    """The report page of :func:`study_numbers`' numbers.

    Parameters
    ----------
    n : dict

    Returns
    -------
    str
    """
    u = n["units"] or "s"
    parts = [f"<h1>Study report: {html.escape(n['task'])}</h1>",
             f"<p>Cell {html.escape(n['cell'])}, condition {html.escape(n['condition'])}, fit rule "
             f"{html.escape(n['fit_rule'])}; {len(n['trials'])} trials done"
             f"{'' if n['status']['complete'] else ' (the study is not complete)'}; {n['interrupted']} attempt(s) "
             "cut short (not counted).</p>"]
    st = n["status"]["operators"]
    parts.append(_table(["operator", "trials done", "planned"], [[o["id"], o["trials_done"], o["trials_planned"]]
                                                                 for o in st], "Progress"))
    if "by_condition" in n:
        for c, part in n["by_condition"].items():
            parts.append(f"<h2 class='condition'>Condition {html.escape(c)}</h2>")
            parts += _sections(part, u, "h3")
    else:
        parts += _sections(n, u, "h2")
    parts.append("<p>Data: trials.csv / trials.parquet, answers.csv / answers.parquet (trials.md describes "
                 "them), every number: report.json.</p>")
    css = ("body{font-family:system-ui,sans-serif;margin:2em auto;max-width:70em;color:#222}"
           "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.25em .6em;"
           "text-align:right}th{background:#f3f3f3}caption{font-weight:600;text-align:left;padding:.3em 0}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>Study report</title><style>{css}</style>"
            f"</head><body>{''.join(parts)}</body></html>")


def _sections(n: dict, u: str, h: str) -> list[str]:
    """The report's sections of one condition's numbers (headings ``h``)."""
    from vaplan.sim.reporting import svg_curves

    parts = []
    parts.append("<h2>Modules (Table 5.1 / 6.2 layout)</h2>")
    for who, rows in n["modules"].items():
        parts.append(_table(["subtask", "mode", "n", "success", "95% CI", f"time ({u})", "95% CI"],
                            [[r["subtask"], r["mode"], r["n"], _f(r["success"], 3), _ci(*r["success_ci"]),
                              _f(r["time"]), _ci(*r["time_ci"])] for r in rows],
                            f"{'Pooled' if who == 'pooled' else 'Operator ' + who}: the data phase's fit"))
    parts.append("<h2>Learning across data rounds</h2>")
    parts.append(svg_curves({op: [(p["round"], p["mean_cost"]) for p in pts] for op, pts in n["learning"].items()},
                            xlabel="data round", ylabel=f"mean trial time ({u})"))
    parts.append(svg_curves({op: [(p["round"], p["mean_manual_time"]) for p in pts]
                             for op, pts in n["learning"].items()}, xlabel="data round",
                            ylabel=f"mean manual execution ({u})"))
    parts.append("<h2>Predicted vs measured per level (Table 5.2 / 6.3 layout)</h2>")
    if not n["levels"]:
        parts.append("<p>No validation trials yet.</p>")
    for who, c in n["levels"].items():
        parts.append(_table(["level", f"predicted ({u})", f"measured ({u})", "n", "stderr", "error"],
                            [[r["level"], _f(r["predicted"]), _f(r["measured"]), r["n"], _f(r["stderr"]),
                              "&ndash;" if not r["predicted"] or not r["measured"] else
                              f"{100 * (r['measured'] - r['predicted']) / r['measured']:+.1f}%"] for r in c["levels"]],
                            f"{'Pooled' if who == 'pooled' else 'Operator ' + who}: average error "
                            f"{_pct(c['average_error'])}"))
    parts.append("<h2>Per-operator optimum and low performers</h2>")
    po = n.get("pooled_optimum")
    if po:
        parts.append(f"<p>Pooled optimum: level {po['level']} (autonomous {html.escape(', '.join(po['autonomous']) or '-')}),"
                     f" E = {_f(po['expected_cost'])} {u}.</p>")
    parts.append(_table(["operator", "optimal level", "autonomous", f"E own ({u})", f"E under pooled plan ({u})",
                         "low performer", f"E difference ({u})"],
                        [[r["operator"], r["optimal_level"], html.escape(", ".join(r["autonomous"]) or "-"),
                          _f(r["expected_cost"]), _f(r.get("under_pooled_plan")), _f(r["low_performer"]), _f(r["E"])]
                         for r in n["per_operator"]], "Each operator's own fit"))
    dg = n.get("diagnostics")
    parts.append("<h2>Diagnostics (Tables 5.5 / 5.6 layout)</h2>")
    if dg and "error" not in dg:
        e = dg["eq_3_36"]
        parts.append(_table(["level", "subtask", "mu'", "rhs", "|difference|"],
                            [[r["level"], r["subtask"], _f(r["mu_prime"]), _f(r["rhs"]), _f(r["difference"])]
                             for r in e["rows"]], f"Eq. 3.36; closest level {e['closest_level']}"
                            + (f" ({e['closest_level_unknown']})" if e.get("closest_level_unknown") else "")))
        rb = dg["robustness"]
        parts.append(_table(["j", "subtask", "mu(M_j)", "(1-r)/r", "ratio", "holds"],
                            [[r["j"], r["subtask"], _f(r["mu_M"]), _f(r["odds"]), _f(r["ratio"]), _f(r["holds"])]
                             for r in rb["rows"]], f"Eq. 3.44/3.45: {rb['verdict']}"))
    else:
        parts.append(f"<p>{html.escape((dg or {}).get('error', 'no data phase yet'))}</p>")
    parts.append("<h2>Workload</h2>")
    if n["workload"]:
        items = sorted({i for d in n["workload"].values() for i in d})
        parts.append(_table(["level", *items], [[lv, *(f"{_f(d[i]['mean'], 3)} (n={d[i]['n']})" if i in d
                                                       else "&ndash;" for i in items)]
                                                for lv, d in n["workload"].items()],
                            "Mean answer per level (NASA-TLX 0..100, raw_tlx their mean; Likert 1..scale)"))
    else:
        parts.append("<p>No questionnaire answered yet.</p>")
    s = n["session"]
    parts.append("<h2>Session length</h2>")
    parts.append(f"<p>Trial time per participant (the task's clock): mean {_f(s['mean_trial_time'])} {u} "
                 f"({_f((s['mean_trial_time'] or 0) / 60, 3)} min), range {_f(s['min_trial_time'])}&ndash;"
                 f"{_f(s['max_trial_time'])} {u}; set-up, breaks and questionnaires come on top.</p>")
    phases = list(next(iter(s["operators"].values()))["phases"]) if s["operators"] else []
    parts.append(_table(["operator", *(f"{p} ({u})" for p in phases), f"total ({u})", "wall (s)"],
                        [[op, *(_f(v["phases"][p]["trial_time"]) for p in phases), _f(v["trial_time"]), _f(v["wall"])]
                         for op, v in s["operators"].items()], "Per operator"))
    parts.append("<h2>Power of the validation phase</h2>")
    parts.append(_table(["levels", f"predicted difference ({u})", "n", "sd", "power", "n per level for 80%"],
                        [[f"{r['levels'][0]} vs {r['levels'][1]}", _f(r["predicted_difference"]),
                          " / ".join(map(str, r["n"])), " / ".join(_f(x) for x in r["sd"]),
                          "&ndash;" if r["power"] is None else f"{100 * r['power']:.0f}%", _f(r["n_for_80"])]
                         for r in n["power"]],
                        "Two-sided two-sample test, alpha 0.05, normal approximation"))
    return [x.replace("<h2>", f"<{h}>").replace("</h2>", f"</{h}>") for x in parts]


def pdf_engine() -> tuple[str, list[str]] | None:
    """The PDF engine found: ``("weasyprint", [])``, ``("wkhtmltopdf", [path])`` or
    ``("chromium", [path])`` (a headless Chromium or Chrome); None when none is installed.

    Returns
    -------
    tuple or None
    """
    import importlib.util

    if os.environ.get("VAPLAN_PDF") == "none":
        return None
    if importlib.util.find_spec("weasyprint") is not None:
        return "weasyprint", []
    for name, exe in (("wkhtmltopdf", "wkhtmltopdf"), ("chromium", "chromium"), ("chromium", "chromium-browser"),
                      ("chromium", "google-chrome")):
        p = shutil.which(exe)
        if p:
            return name, [p]
    return None


def _pdf(engine, html_path: str, pdf_path: str) -> bool:
    name, cmd = engine
    if name == "weasyprint":
        import weasyprint

        weasyprint.HTML(filename=html_path).write_pdf(pdf_path)
        return True
    if name == "wkhtmltopdf":
        args = [cmd[0], "--quiet", html_path, pdf_path]
    else:
        args = [cmd[0], "--headless", "--no-sandbox", "--disable-gpu", "--no-pdf-header-footer",
                f"--print-to-pdf={pdf_path}", "file://" + os.path.abspath(html_path)]
    try:
        subprocess.run(args, capture_output=True, timeout=120, check=True)
    except (OSError, subprocess.SubprocessError):
        return False
    return os.path.exists(pdf_path)


def write_report(study, *, pdf: bool = True) -> dict:
    """Write the report files of ``study`` (see the module docstring).

    Parameters
    ----------
    study : Study
    pdf : bool, default True
        Also ``report.pdf`` when a PDF engine is found.

    Returns
    -------
    dict
        ``written`` (file names), ``pdf_engine`` (the engine used, or None), ``numbers``.
    """
    import csv

    import pyarrow as pa
    import pyarrow.parquet as pq

    from vaplan._files import atomic_write

    n = study_numbers(study)
    written = []
    atomic_write(study.path("report.json"), json.dumps(n, indent=2, default=float))
    written.append("report.json")
    page = render_html(n)
    atomic_write(study.path("report.html"), page)
    written.append("report.html")
    types = {"operator": pa.string(), "phase": pa.string(), "plan": pa.string(), "level": pa.int64(),
             "trial_index": pa.int64(), "cost": pa.float64(), "outcome": pa.string(), "condition": pa.string(),
             "block": pa.string(), "form": pa.string(), "item": pa.string(), "value": pa.float64()}
    for stem, cols, rows in (("trials", TRIAL_COLUMNS, n["trials"]), ("answers", ANSWER_COLUMNS, n["answers"])):
        with open(study.path(f"{stem}.csv"), "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for r in rows:
                w.writerow(["" if r[c] is None else r[c] for c in cols])
        table = pa.table({c: pa.array([r[c] for r in rows], type=types[c]) for c in cols})
        pq.write_table(table, study.path(f"{stem}.parquet"))
        written += [f"{stem}.csv", f"{stem}.parquet"]
    atomic_write(study.path("trials.md"), _DICTIONARY.replace("{units}", n["units"] or "s"))
    written.append("trials.md")
    used = None
    engine = pdf_engine() if pdf else None
    if engine is not None and _pdf(engine, study.path("report.html"), study.path("report.pdf")):
        used = engine[0]
        written.append("report.pdf")
    return {"written": written, "pdf_engine": used, "numbers": n}
