"""The experiment's HTML report: Tables 6.1-6.4 and 2.1-2.3 layouts (module tables under both counting
rules), the cost curves and the learning rounds (inline SVG)."""

from __future__ import annotations

import html

from vaplan._text import plural
from vaplan.sim.reporting import (
    MODULE_HEAD,
    learning_section,
    level_curves,
    module_rows,
    svg_curves,
)
from vaplan.sim.reporting import fmt as _fmt

__all__ = ["write_report"]


def _restarts(s: dict) -> str:
    r = s.get("restarts") or {}
    return f"{r.get('data', 0)} in the data phase, {r.get('levels', 0)} in the level trials"


def write_report(summary: dict, path: str) -> None:
    """Write the HTML report of one condition's :func:`~vaplan.sim.picking.pick_experiment.run_experiment`."""
    s = summary
    rows = "".join(
        f"<tr><td>{r['level']}</td><td>{html.escape(', '.join(r['autonomous']) or '-')}</td>"
        f"<td>{_fmt(r['predicted'])}</td><td>{_fmt(r['measured'])}</td>"
        f"<td>{_fmt(r.get('predicted_first_pass'))}</td><td>{_fmt(r.get('first_pass'))}</td>"
        f"<td>{_fmt(r.get('predicted_first_pass_success'), 2)}</td><td>{_fmt(r.get('first_pass_success'), 2)}</td>"
        f"<td>{r['n']}</td></tr>"
        for r in s["levels"])
    err = s.get("average_error")
    ferr = s.get("first_pass_average_error")
    mods = module_rows(s, s.get("thesis_counting"))
    curve = level_curves(s["levels"], xlabel="autonomy level (VAP+ ladder)", ylabel="cost (s)")
    learn = learning_section(s)
    ch2 = ""
    c2 = s.get("chapter2")
    if c2:
        a_ls = sorted(c2["table_2_1"], key=int)
        head = "".join(f"<th>A_L {a}</th>" for a in a_ls)
        t21 = "".join(f"<td>{_fmt(c2['table_2_1'][a]['mean'], 1)} ({_fmt(c2['table_2_1'][a]['variance'], 1)})</td>" for a in a_ls)
        t22 = "".join(f"<td>{100 * c2['table_2_2'][a]:.0f}%</td>" for a in a_ls)
        t23 = c2["table_2_3"]
        ch2 = (f"<h2>Ch. 2 VAP experiment (ranking {html.escape(', '.join(c2['ranking']))}; "
               f"A_L = {html.escape(c2['a_l_meaning'])})</h2>"
               f"<h3>Table 2.1 layout: completion time, mean (variance)</h3><table><tr><th></th>{head}</tr>"
               f"<tr><td>{s['condition']}</td>{t21}</tr></table>"
               f"<h3>Table 2.2 layout: failure rates</h3><table><tr><th></th>{head}</tr>"
               f"<tr><td>{s['condition']}</td>{t22}</tr></table>"
               f"<h3>Table 2.3 layout: operator-chosen A_L</h3><table><tr><th>Setting</th><th>Faults</th>"
               f"<th>Time per item</th><th>Favoured A_L</th></tr><tr><td>{s['condition']}</td>"
               f"<td>{100 * t23['faults']:.0f}%</td><td>{_fmt(t23['time_per_item'])} s</td>"
               f"<td>{t23['favoured_a_l']}</td></tr></table>"
               + svg_curves({"time (s)": [(int(a), c2["table_2_1"][a]["mean"]) for a in a_ls],
                             "failure (%)": [(int(a), 100 * c2["table_2_2"][a]) for a in a_ls]},
                            xlabel="A_L (autonomous subtasks)", ylabel="s / %"))
    tm = s.get("timing", {})
    doc = f"""<!doctype html><html><head><meta charset="utf-8"><title>vaplan picking cell: {s['condition']}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:1em auto}}table{{border-collapse:collapse;margin:.5em 0}}
td,th{{border:1px solid #999;padding:2px 8px;text-align:right}}</style></head><body>
<h1>Simulated bin picking, {html.escape(s['condition'])}</h1>
<p>{plural(s['operators'], 'simulated operator')}, {plural(s['trials'], 'trial')} each per phase, seed {s['seed']}.
Optimal level {s['optimal_level']} (optimum: {html.escape(', '.join(s['optimum']['autonomous']) or 'all manual')},
E = {_fmt(s['optimum']['expected_cost'])} s).</p>
<h2>Module performance (Tables 6.1/6.2 layout), under our counting and the thesis'</h2>
<table>{MODULE_HEAD.format(n="")}{mods}</table>
<p>Local: a fault is a failure of the module where it happened, a re-try is folded into the attempt
that follows it. Thesis (section 6.2): a hard fault charges every module run before it in its trial,
a re-try is a failed attempt of its module.</p>
<h2>Predicted and measured cost per autonomy level (Tables 6.3/6.4 layout)</h2>
<table><tr><th rowspan="2">Level</th><th rowspan="2">Autonomous</th><th colspan="2">time to finish (s)</th>
<th colspan="2">first pass (s)</th><th colspan="2">first pass picks</th><th rowspan="2">n</th></tr>
<tr><th>Pred.</th><th>Meas.</th><th>Pred.</th><th>Meas.</th><th>Pred.</th><th>Meas.</th></tr>{rows}
<tr><td colspan="3">Av. Error</td><td>{'n/a' if err is None else f'{100 * err:+.1f}%'}</td><td></td>
<td>{'n/a' if ferr is None else f'{100 * ferr:+.1f}%'}</td><td colspan="3"></td></tr></table>
<p>Time to finish: every trial ran until the pick succeeded, a hard fault sending the arm
back to the imaging pose (fitted {_fmt(s.get('home_time'))} s) and restarting; restarts: {_restarts(s)};
trials that hit the restart cap (an abort): {s.get('capped', 0)}. First pass (the thesis' measure,
section 6.2): the time to the first grasp outcome or hard fault, against the fitted task's expected
time of one pass (a failure ends it).</p>
{curve}
{learn}
{ch2}
<p>Simulated {_fmt(tm.get('sim_seconds'), 0)} s in {_fmt(tm.get('worker_seconds'), 0)} s of worker time
({_fmt(tm.get('real_time_factor'), 1)}x real time), {tm.get('frames')} camera frames.</p>
</body></html>"""
    with open(path, "w") as fh:
        fh.write(doc)
