"""The disinfection experiment's HTML report: Tables 5.1-5.6 layouts and the cost curves (inline SVG)."""

from __future__ import annotations

import html

from vaplan._text import plural
from vaplan.sim.reporting import MODULE_HEAD, learning_section, level_curves, module_rows
from vaplan.sim.reporting import fmt as _f

__all__ = ["write_report"]

_NAMES = {"P1": "Target Id", "P2": "Alignment", "P3": "Object track", "P4": "Kinematics", "P5": "Tracking",
          "P6": "Placement", "P7": "Coverage"}


def _thesis_plan(tc: dict) -> str:
    """What VAP+ makes of the thesis-counted fit, in a sentence."""
    best = tc.get("optimum")
    if not best:
        return html.escape(f"Under the thesis' counting no plan can be priced: {tc.get('plan_error', 'no fit')}.")
    return (f"Under the thesis' counting VAP+ chooses level {tc.get('optimal_level')} (optimum "
            f"{html.escape(', '.join(best['autonomous']) or 'all manual')}, E = {_f(best['expected_cost'])} s).")


def _tables(s: dict, title: str) -> str:
    subs = sorted(set(s["autonomous_success"]) | set(s["manual_success"]))
    tc = s.get("thesis_counting") or {}
    t51 = module_rows(s, s.get("thesis_counting"), names=_NAMES, with_n=True)
    levels = s["levels"]
    head = "".join(f"<th>{r['level']}</th>" for r in levels)
    t52 = "".join("<tr><td>{}</td>{}</tr>".format(k, "".join(
        f"<td>{'A' if k in r['autonomous'] else 'M'}</td>" for r in levels)) for k in subs)
    t52 += "<tr><td>predicted</td>" + "".join(f"<td>{_f(r['predicted'])}</td>" for r in levels) + "</tr>"
    t52 += "<tr><td>measured</td>" + "".join(f"<td>{_f(r['measured'])} &plusmn; {_f(r['stderr'])}</td>"
                                             for r in levels) + "</tr>"
    t55 = "".join(f"<tr><td>{r['level']}</td><td>{r['subtask']}</td><td>{_f(r['mu_prime'], 2)}</td>"
                  f"<td>{_f(r['rhs'], 2)}</td><td>{_f(r['difference'], 2)}</td></tr>" for r in s["table_5_5"]["rows"])
    rb = s["table_5_6"]
    t56 = "".join(f"<tr><td>{r['subtask']}</td><td>{_f(r['mu_M'])}</td><td>{_f(r['odds'], 4)}</td>"
                  f"<td>{_f(r['ratio'], 3)}</td></tr>" for r in rb["rows"])
    err = s.get("average_error")
    curve = level_curves(levels, xlabel="level", ylabel="trial time, s")
    return f"""<h2>{html.escape(title)}</h2>
<p>{plural(s['operators'], 'simulated operator')}. Optimal level {s['optimal_level']}; optimum
{html.escape(', '.join(s['optimum']['autonomous']) or 'all manual')} (E = {_f(s['optimum']['expected_cost'])} s).
Average error {'n/a' if err is None else f'{100 * err:+.1f}%'}; mean coverage {_f(100 * (s['coverage']['mean'] or 0))}%.</p>
<table border="1"><caption>Module success and time (Table 5.1 layout) under our counting and the thesis'
(a fault charges every module run before it in its trial, a re-try is a failure), n autonomous/manual</caption>
{MODULE_HEAD.format(n='<th rowspan="2">n local</th><th rowspan="2">n thesis</th>')}{t51}</table>
<p>{_thesis_plan(tc)} The plans run are the local fit's.</p>
<table border="1"><caption>Level plans, predicted and measured cost (Table 5.2 layout)</caption>
<tr><th>Module</th>{head}</tr>{t52}</table>
{curve}
<table border="1"><caption>Eq. 3.36 (Table 5.5 layout); closest level {s['table_5_5'].get('closest_level')}</caption>
<tr><th>L</th><th>subtask</th><th>mu'</th><th>mu ln(f_H) int delta-mu</th><th>difference</th></tr>{t55}</table>
<table border="1"><caption>Eq. 3.44 (Table 5.6 layout): {html.escape(str(rb['verdict']))},
{_f(rb['lhs'], 4)} &lt; {_f(rb['rhs'], 3)}</caption>
<tr><th>subtask</th><th>mu(M_j)</th><th>(1-r)/r</th><th>sum mu(M)/mu(P)</th></tr>{t56}</table>"""


def write_report(summary: dict, path: str) -> None:
    """Write the HTML report of a ``summary.json`` dict to ``path``."""
    s = summary
    parts = [_tables(s, f"Operator set: {s.get('operator_set', 'average')}"), learning_section(s)]
    low = s.get("low_performer")
    if low and low is not s and "levels" in low and s.get("operator_set") != "low":
        parts.append(_tables(low, "Low performer (Tables 5.3, 5.4)"))
    pt = s.get("perturbation")
    if pt:
        rows = "".join(f"<tr><td>{k}</td><td>{_f(pt[k]['before'])}</td><td>{_f(pt[k]['after'])}</td>"
                       f"<td>{pt[k]['aborted']}</td></tr>" for k in ("fixed", "adaptive"))
        parts.append(f"<h2>Perturbation: glare on {html.escape(pt['node'])} from trial {pt['from_trial']}</h2>"
                     "<table border='1'><tr><th>policy</th><th>mean before, s</th><th>mean after, s</th>"
                     f"<th>aborted</th></tr>{rows}</table>")
    tm = s.get("timing", {})
    parts.append(f"<p>Simulated {_f(tm.get('task_seconds'), 0)} s of task time in {_f(tm.get('worker_seconds'), 0)} s "
                 f"of worker time ({_f(tm.get('real_time_factor'), 1)}x real time), {tm.get('frames')} frames.</p>")
    doc = ("<!doctype html><html><head><meta charset='utf-8'><title>vaplan disinfection cell</title></head><body>"
           "<h1>Simulated disinfection (thesis Ch. 5)</h1>" + "\n".join(parts) + "</body></html>")
    with open(path, "w") as fh:
        fh.write(doc)
