"""The experiments' HTML reports: number formatting, inline SVG curves, the predicted and measured
cost per level, the module tables under both counting rules.

Each cell lays out its own tables (the thesis' Tables 5.x or 6.x); what they draw with is here.
"""

from __future__ import annotations

import html
import math

__all__ = ["fmt", "svg_curves", "level_curves", "module_rows", "MODULE_HEAD", "learning_section"]


def fmt(x, d: int = 1) -> str:
    """``x`` with ``d`` decimals, ``n/a`` for None or a non-finite number.

    Parameters
    ----------
    x : float or None
    d : int, default 1

    Returns
    -------
    str
    """
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{d}f}"


def svg_curves(series: dict[str, list[tuple[float, float]]], *, xlabel: str, ylabel: str, w: int = 420,
               h: int = 260) -> str:
    """A small line chart as inline SVG (the experiments' reports).

    Parameters
    ----------
    series : dict of str to list of (float, float)
        Each line's name and points (``y`` None or not finite: left out).
    xlabel, ylabel : str
        The axes' labels.
    w, h : int, default 420, 260
        The chart's size in pixels.

    Returns
    -------
    str
        ``<svg>...</svg>``, or a paragraph when there is nothing to draw.
    """
    pts = [p for s in series.values() for p in s if p[1] is not None and math.isfinite(p[1])]
    if not pts:
        return "<p>(no data)</p>"
    x0, x1 = min(p[0] for p in pts), max(p[0] for p in pts)
    y0, y1 = min(p[1] for p in pts), max(p[1] for p in pts)
    if x1 == x0:
        x1 = x0 + 1
    pad = 0.1 * (y1 - y0 or 1.0)
    y0, y1 = y0 - pad, y1 + pad
    L, R, T, B = 50, 10, 10, 40

    def X(x):
        return L + (x - x0) / (x1 - x0) * (w - L - R)

    def Y(y):
        return T + (y1 - y) / (y1 - y0) * (h - T - B)

    colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"]
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-size="11">',
             f'<line x1="{L}" y1="{h - B}" x2="{w - R}" y2="{h - B}" stroke="black"/>',
             f'<line x1="{L}" y1="{T}" x2="{L}" y2="{h - B}" stroke="black"/>']
    for k in range(int(x0), int(x1) + 1):
        parts.append(f'<text x="{X(k):.1f}" y="{h - B + 14}" text-anchor="middle">{k}</text>')
    for j in range(5):
        y = y0 + j * (y1 - y0) / 4
        parts.append(f'<text x="{L - 4}" y="{Y(y) + 4:.1f}" text-anchor="end">{y:.1f}</text>')
    parts.append(f'<text x="{(L + w - R) / 2}" y="{h - 6}" text-anchor="middle">{html.escape(xlabel)}</text>')
    parts.append(f'<text x="12" y="{(T + h - B) / 2}" transform="rotate(-90 12 {(T + h - B) / 2})" '
                 f'text-anchor="middle">{html.escape(ylabel)}</text>')
    for i, (name, s) in enumerate(series.items()):
        c = colours[i % len(colours)]
        good = [(x, y) for x, y in s if y is not None and math.isfinite(y)]
        if not good:
            continue
        parts.append('<polyline fill="none" stroke="{}" stroke-width="2" points="{}"/>'.format(
            c, " ".join(f"{X(x):.1f},{Y(y):.1f}" for x, y in good)))
        for x, y in good:
            parts.append(f'<circle cx="{X(x):.1f}" cy="{Y(y):.1f}" r="3" fill="{c}"/>')
        parts.append(f'<text x="{w - R - 120}" y="{T + 14 + 14 * i}" fill="{c}">{html.escape(name)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def level_curves(levels: list[dict], *, xlabel: str, ylabel: str) -> str:
    """The predicted and the measured cost per autonomy level of a summary's ``levels`` rows.

    Parameters
    ----------
    levels : list of dict
        Rows with ``level``, ``predicted``, ``measured``.
    xlabel, ylabel : str
        The axes' labels.

    Returns
    -------
    str
        Inline SVG (:func:`svg_curves`).
    """
    return svg_curves({"predicted": [(r["level"], r["predicted"]) for r in levels],
                       "measured": [(r["level"], r["measured"]) for r in levels]}, xlabel=xlabel, ylabel=ylabel)


#: The header of :func:`module_rows`' table: the local fit's four columns, then the thesis-counted fit's.
MODULE_HEAD = ('<tr><th rowspan="2">Module</th><th colspan="4">local (ours)</th><th colspan="4">thesis</th>{n}</tr>'
               '<tr>' + '<th>A prob.</th><th>A time (s)</th><th>M prob.</th><th>M time (s)</th>' * 2 + '</tr>')


def module_rows(local: dict, thesis: dict | None, *, names: dict | None = None, with_n: bool = False) -> str:
    """Table 5.1/6.2 rows: per subtask the local fit's success probability and time of each mode,
    then the thesis-counted fit's (``summary.json``'s top level and its ``thesis_counting``).

    Parameters
    ----------
    local : dict
        The local fit's module table (``autonomous_success``, ``manual_success``,
        ``autonomous_time``, ``manual_time``, ``module_n``).
    thesis : dict or None
        The thesis-counted fit's (``n/a`` cells without it).
    names : dict, optional
        A label after each subtask.
    with_n : bool, default False
        End each row with the executions ``n`` autonomous/manual, local then thesis.

    Returns
    -------
    str
        ``<tr>`` rows.
    """
    subs = sorted(set(local["autonomous_success"]) | set(local["manual_success"]))
    out = []
    for k in subs:
        cells = []
        for t in (local, thesis or {}):
            cells += [fmt(t.get("autonomous_success", {}).get(k), 2), fmt(t.get("autonomous_time", {}).get(k)),
                      fmt(t.get("manual_success", {}).get(k), 2), fmt(t.get("manual_time", {}).get(k))]
        if with_n:
            cells += ["{}/{}".format(t.get("module_n", {}).get(f"{k}/autonomous", 0),
                                     t.get("module_n", {}).get(f"{k}/manual", 0)) for t in (local, thesis or {})]
        label = html.escape(f"{k} {(names or {}).get(k, '')}".strip())
        out.append(f"<tr><td>{label}</td>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return "".join(out)


def _choice(fit: dict) -> str:
    if fit.get("choice") is None:
        return html.escape(f"none: {fit.get('plan_error', 'no plan')}")
    return html.escape(", ".join(fit["choice"]) or "all manual")


def learning_section(s: dict) -> str:
    """An experiment's learning analysis (``summary["learning"]``, :func:`vaplan.sim.phases.learning`)
    as HTML: per window and counting rule, a table of each round's VAP+ choice and manual modules,
    and the predicted cost curves, one per round (empty without rounds).

    Parameters
    ----------
    s : dict
        The summary.

    Returns
    -------
    str
    """
    rounds = s.get("learning") or []
    if not rounds:
        return ""
    stable = s.get("learning_stable_from") or {}
    parts = ["<h2>Learning: the fit after each data round (the layout of Figs. 6.3/6.4)</h2>"]
    views = [(w, t, lambda e, w=w: e[w], stable.get(w)) for w, t in
             (("this_round", "from that round's trials"), ("cumulative", "from every round so far"))]
    if all("thesis_counting" in e for e in rounds):
        ts = stable.get("thesis_counting") or {}
        views += [(w, t + ", the thesis' counting", lambda e, w=w: e["thesis_counting"][w], ts.get(w)) for w, t in
                  (("this_round", "from that round's trials"), ("cumulative", "from every round so far"))]
    for _window, title, fit_of, stable_at in views:
        curves = {f"trial {e['round']}": list(enumerate(fit_of(e)["predicted"])) for e in rounds
                  if fit_of(e)["predicted"] is not None}
        rows = "".join(
            f"<tr><td>{e['round']}</td><td>{fit_of(e)['optimal_level']}</td>"
            f"<td>{_choice(fit_of(e))}</td>"
            + "".join(f"<td>{fmt(fit_of(e)['manual_success'].get(k), 2)} / {fmt(fit_of(e)['manual_time'].get(k))}</td>"
                      for k in sorted(fit_of(e)["manual_success"]))
            + "</tr>" for e in rounds)
        subs = sorted(fit_of(rounds[0])["manual_success"])
        head = "".join(f"<th>{k} manual p / s</th>" for k in subs)
        parts.append(f"<h3>Fitted {title}; the choice stops changing at trial {stable_at}</h3>"
                     f"<table><tr><th>Trial</th><th>Optimal level</th><th>VAP+ choice</th>{head}</tr>{rows}</table>"
                     + svg_curves(curves, xlabel="autonomy level (VAP+ ladder)", ylabel="predicted cost (s)"))
    return "\n".join(parts)
