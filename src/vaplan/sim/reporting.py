"""The experiments' HTML reports: number formatting, inline SVG curves, the predicted and measured
cost per level.

Each cell lays out its own tables (the thesis' Tables 5.x or 6.x); what they draw with is here.
"""

from __future__ import annotations

import html
import math

__all__ = ["fmt", "svg_curves", "level_curves"]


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
