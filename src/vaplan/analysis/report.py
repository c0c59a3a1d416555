"""One self-contained HTML report of a task (``vaplan report``): level table, cost curve with credible
bands and the global optimum, f_H and the Tables 5.5/5.6-style diagnostics, the tornado plot, and
per-operator plans when a trial store is given. PNGs are embedded (base64) and also written beside
the page as ``<stem>_<figure>.png``."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
import os
import pathlib
from collections.abc import Callable
from dataclasses import dataclass

from vaplan.model import Task

__all__ = ["ReportResult", "write_report", "STEPS"]

STEPS = ("levels", "uncertainty", "diagnostics", "sensitivity", "operators", "page")


@dataclass(frozen=True)
class ReportResult:
    """Where the report went: the page and the PNGs written beside it."""

    html: str
    images: tuple[str, ...]


def _f(x) -> str:
    if x is None:
        return "&ndash;"
    if isinstance(x, float) and math.isinf(x):
        return "&infin;"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float | int):
        return f"{x:.4g}"
    return html.escape(str(x))


def _table(head, rows, caption: str | None = None) -> str:
    cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
    th = "".join(f"<th>{html.escape(str(h))}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table>{cap}<thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _img(path: str, alt: str) -> str:
    data = base64.b64encode(pathlib.Path(path).read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"><figcaption>{html.escape(alt)}</figcaption></figure>'


CSS = """body{font-family:system-ui,sans-serif;margin:2em auto;max-width:70em;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3}caption{font-weight:600;text-align:left;padding:.3em 0}
img{max-width:100%}.note{color:#7a4b00;background:#fff6e0;padding:.4em .8em;border-left:3px solid #e0a000}
figure{margin:1em 0}figcaption{color:#666;font-size:.9em}"""


def write_report(task: Task, out, *, store=None, samples: int = 2000, seed: int = 0, top: int = 15,
                 progress: Callable[[str], None] | None = None, run: dict | None = None) -> ReportResult:
    """Build the report of ``task`` at ``out`` (an ``.html`` path). ``store``: trial store (path, URL,
    open store or event table) for per-operator plans and the operator spread of the diagnostics.
    ``progress(step)`` is called after each of :data:`STEPS`; ``run`` passes Dask options
    (``scheduler``, ``local``, ``workers``) to the per-operator sweep."""
    from vaplan.analysis.diagnostics import diagnostics, plot_fh
    from vaplan.analysis.sensitivity import SensitivityResult, sensitivity, tornado_plot
    from vaplan.analysis.sweep import operator_plans
    from vaplan.analysis.uncertainty import uncertainty
    from vaplan.planners import levels, optimum
    from vaplan.plots import plot_levels, pyplot

    step = progress or (lambda s: None)
    out = pathlib.Path(out)
    stem = os.fspath(out.with_suffix(""))
    units = f" ({task.units})" if task.units else ""

    lv = levels(task)
    best = optimum(task)
    step("levels")
    unc = uncertainty(task, samples=samples, seed=seed)
    step("uncertainty")
    curve = stem + "_levels.png"
    plot_levels(lv, best, curve, band=(unc.bands[:, 0], unc.bands[:, 2]))

    diag = diagnostics(task, store=store)
    fh = stem + "_fh.png"
    plot_fh(diag, fh)
    step("diagnostics")

    sens = sensitivity(task)
    assert isinstance(sens, SensitivityResult)  # uncertainty above takes two-mode tasks only
    plt = pyplot()
    fig = tornado_plot(sens, top=top)
    tornado = stem + "_tornado.png"
    fig.savefig(tornado, dpi=110)
    plt.close(fig)
    step("sensitivity")

    ops = operator_plans(task, store, **(run or {})) if store is not None else []
    step("operators")

    parts = [_heading(task)]
    parts += _levels_section(task, lv, best, unc, curve, samples=samples, units=units)
    parts += _diagnostics_section(diag, fh)
    parts += _sensitivity_section(sens, tornado, top=top)
    if store is not None:
        parts += _operators_section(ops, units=units)
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(task.name)}</title>"
            f"<style>{CSS}</style></head><body>{''.join(parts)}</body></html>\n")
    from vaplan._files import atomic_write

    atomic_write(out, page)
    step("page")
    return ReportResult(os.fspath(out), (curve, fh, tornado))


def _heading(task: Task) -> str:
    """The title and the line saying when, from what, and how big."""
    return (f"<h1>{html.escape(task.name)}</h1>"
            f"<p>vaplan report, {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}; source "
            f"{html.escape(str(task.source or ''))}; {len(task.nodes)} nodes, {len(task.switchable)} switchable subtasks.</p>")


def _levels_section(task: Task, lv, best, unc, curve: str, *, samples: int, units: str) -> list[str]:
    """The VAP+ levels with their credible bands, the optimal level against the global optimum,
    and the cost curve."""
    subtasks = list(task.switchable)
    head = ["level", "switched"] + subtasks + [f"E(start){units}", "2.5 %", "97.5 %", "P(optimal)"]
    rows = []
    for L, level in enumerate(lv.levels):
        auto = set(level.autonomous)
        mark = " &#9733;" if L == lv.optimal_level else ""
        rows.append([f"{L}{mark}", _f(level.switched)] + ["A" if s in auto else "M" for s in subtasks]
                    + [_f(level.expected_cost), _f(float(unc.bands[L, 0])), _f(float(unc.bands[L, 2])),
                       _f(float(unc.p_level_optimal[L]))])
    parts = ["<h2>VAP+ autonomy levels (Alg. 3.1)</h2>",
             _table(head, rows, f"A/M: autonomous/manual; credible bands from {samples} posterior samples "
                                "(fitted annotations; parameters without them are fixed)")]
    gap = lv.levels[lv.optimal_level].expected_cost - best.expected_cost
    parts.append(f"<p>Optimal level {lv.optimal_level} (E = {_f(lv.levels[lv.optimal_level].expected_cost)}); "
                 f"global optimum E = {_f(best.expected_cost)} ({html.escape(best.method)}), autonomous "
                 f"{{{html.escape(', '.join(best.autonomous))}}}; greedy gap {_f(gap)}; curve "
                 f"{'convex' if lv.convex else 'not convex'}.")
    if unc.expected_regret is not None:
        parts.append(f" Expected regret of the point-estimate optimum: {_f(unc.expected_regret)}.")
    parts.append("</p>")
    parts.append(_img(curve, "Cost curve over the autonomy levels with 95 % credible band and the global optimum"))
    return parts


def _diagnostics_section(diag, fh: str) -> list[str]:
    """The thesis diagnostics: f_H, the Eq. 3.36 table per level, robustness and the verdict."""
    parts = ["<h2>Thesis diagnostics (Ch. 3.4; heuristics, not the exact test)</h2>",
             f"<p>Greedy order {html.escape(' '.join(diag.order))}; delta-mu from "
             f"{html.escape(diag.spread_source)} ({diag.spread}). Definitions: docs/analysis.md.</p>",
             _img(fh, "f_H: manual vs autonomous module cost in the greedy order, fit and envelope (Fig. 5.2 style)"),
             _table(["j", "subtask", "mu(A_j)", "mu(M_j)", "fit", "delta-mu(M_j)", "f'_H", "r_j"],
                    [[p.j, p.subtask, _f(p.mu_a), _f(p.mu_m), _f(p.fit), _f(p.delta_mu), _f(p.envelope), _f(p.r)]
                     for p in diag.points], "f_H points, envelope and reductions (Eq. 3.26, 3.31, 3.37-3.39)"),
             _table(["A_L", "subtask", "mu'", "mu ln(f_H) int delta-mu", "difference"],
                    [[r.level, r.subtask, _f(r.mu_prime), _f(r.rhs),
                      _f(r.difference) + (" &#9733;" if r.level == diag.closest_level else "")] for r in diag.balance],
                    "Eq. 3.36 per level (Table 5.5 layout)"),
             _table(["j", "subtask", "mu(M_j)", "(1 - r_j)/r_j", "sum mu(M)/mu(P)", "Eq. 3.44"],
                    [[r.j, r.subtask, _f(r.mu_m), _f(r.odds), _f(r.ratio),
                      "&ndash;" if r.holds is None else ("holds" if r.holds else "fails")] for r in diag.robustness],
                    f"Robustness (Table 5.6 layout), mu(P) = {diag.plan_cost:.4g}")]
    verdict = (f"Eq. 3.45: {_f(diag.robustness_lhs)} &lt; {_f(diag.robustness_rhs)}: <b>{diag.verdict}</b>" if diag.reductions
               else "f_H is monotone: no reduction needed")
    parts.append(f"<p>{verdict}; mu' monotone: {_f(diag.mu_prime_monotone)}.</p>")
    for note in diag.disagreements:
        parts.append(f'<p class="note">Disagreement with the exact optimum: {html.escape(note)}</p>')
    return parts


def _sensitivity_section(sens, tornado: str, *, top: int) -> list[str]:
    """The tornado plot and the ``top`` most sensitive parameters."""
    return ["<h2>Sensitivity of the optimal plan (thesis 7.3)</h2>",
            _img(tornado, "Tornado: relative room of each parameter before the optimal plan changes"),
            _table(["parameter", "value", "low", "high", "margin"],
                   [[html.escape(p.path), _f(p.value), _f(p.low), _f(p.high), f"{100 * p.relative_margin:.3g} %"]
                    for p in sens.ranking()[:top]], "Most sensitive parameters")]


def _operators_section(ops, *, units: str) -> list[str]:
    """Each operator's optimal level and global optimum, fitted from the trial store."""
    parts = ["<h2>Per-operator plans (fitted per operator from the trial store)</h2>",
             _table(["operator", "optimal level", f"E{units}", "level plan", f"optimum E{units}", "optimum plan"],
                    [[html.escape(r.name), r.optimal_level, _f(r.level_cost),
                      html.escape(", ".join(r.level_plan) or "(all manual)"), _f(r.optimum_cost),
                      html.escape(", ".join(r.optimum_plan) or "(all manual)")] for r in ops])]
    if not ops:
        parts.append("<p>The store has no operator data.</p>")
    return parts
