"""Plots people would rather look at than tables (matplotlib, Agg backend, files only)."""

from __future__ import annotations

import os

__all__ = ["plot_levels", "pyplot"]


def pyplot():
    """matplotlib's ``pyplot`` on the Agg backend (files only, no display): what every vaplan plot
    draws with."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_levels(res, best=None, path: str | os.PathLike = "levels.png", *, band=None, title: str | None = None):
    """The VAP+ cost curve over the autonomy levels (Fig. 5.4 style).

    Marks the optimal level and, when ``best`` (an :class:`~vaplan.planners.OptimumResult`) is given,
    the global optimum as a dashed line. ``band`` optionally gives ``(low, high)`` arrays of a
    credible band per level.
    """
    plt = pyplot()
    xs = [lv.level for lv in res.levels]
    ys = [lv.expected_cost for lv in res.levels]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    if band is not None:
        ax.fill_between(xs, band[0], band[1], color="tab:blue", alpha=0.18, label="credible band")
    ax.plot(xs, ys, "o-", color="tab:blue", label="E(start) per level")
    ol = res.optimal_level
    ax.plot([ol], [ys[ol]], "*", ms=16, color="tab:green", label=f"optimal level {ol}")
    if best is not None:
        ax.axhline(best.expected_cost, ls="--", color="tab:red", lw=1.2,
                   label=f"global optimum {best.expected_cost:.4g} ({best.method})")
    for lv in res.levels[1:]:
        ax.annotate(lv.switched, (lv.level, lv.expected_cost), textcoords="offset points", xytext=(0, 7),
                    ha="center", fontsize=8, color="0.35")
    units = f" ({res.units})" if res.units else ""
    ax.set_xlabel("autonomy level (subtasks switched to autonomous)")
    ax.set_ylabel(f"expected cost{units}")
    ax.set_xticks(xs)
    reading = " (thesis reading)" if getattr(res, "semantics", "finish") == "thesis" else ""
    ax.set_title(title or f"{res.task}: VAP+ cost curve{reading}{'' if res.convex else ' (not convex)'}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    from vaplan._files import save_figure

    save_figure(fig, path)
    plt.close(fig)
    return os.fspath(path)
