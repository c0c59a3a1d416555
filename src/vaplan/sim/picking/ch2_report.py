"""The Ch. 2 experiment's output: Tables 2.1-2.3 in the thesis' layout (:func:`chapter2_tables`)
and Fig. 2.9's plot (:func:`plot_chapter2`), from :func:`~vaplan.sim.picking.ch2_experiment.run_chapter2`'s
summary."""

from __future__ import annotations

import os

__all__ = ["chapter2_tables", "plot_chapter2"]


def _f(x, d: int = 1) -> str:
    return "n/a" if x is None else f"{x:.{d}f}"


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.0f}%"


def chapter2_tables(summary: dict) -> str:
    """Tables 2.1-2.3 of ``summary`` as text, the thesis' layout, the published values under each
    measured row, and VAP's choice beside the operators'.

    Parameters
    ----------
    summary : dict
        ``run_chapter2(...).summary``.

    Returns
    -------
    str
    """
    from vaplan.sim.picking.ch2_worlds import SCENARIO_NAMES

    scs = summary["scenarios"]
    pub = summary["published"]
    levels = [str(a) for a in range(1, 7)]
    lines = [f"Ch. 2 picking experiment: M={summary['operators']} operators, N={summary['trials']} trials "
             f"per operator and level (seed {summary['seed']})", "",
             "Table 2.1  Completion time, fixed mode: mean (variance), s"]
    head = f"{'Setting':<18}" + "".join(f"{'A_L: ' + a if a == '1' else a:>14}" for a in levels)
    lines.append(head)
    for sc, got in scs.items():
        t = got["table_2_1"]
        lines.append(f"{SCENARIO_NAMES[sc]:<18}" + "".join(
            f"{_f(t[a]['time']) + ' (' + _f(t[a]['variance']) + ')':>14}" for a in levels))
        p = pub[sc]
        lines.append(f"{'  thesis':<18}" + "".join(f"{f'{x} ({v})':>14}" for x, v in zip(p["time"], p["variance"],
                                                                                          strict=True)))
    lines += ["", "Table 2.2  Failure rates, fixed mode", head]
    for sc, got in scs.items():
        lines.append(f"{SCENARIO_NAMES[sc]:<18}" + "".join(f"{_pct(got['table_2_2'][a]):>14}" for a in levels))
        lines.append(f"{'  thesis':<18}" + "".join(f"{_pct(x):>14}" for x in pub[sc]["failure"]))
    lines += ["", "Table 2.3  Variable autonomy (operators choose A_L), beside the fixed-mode optimum and VAP's choice",
              f"{'Setting':<18}{'Faults':>8}{'Time per item':>15}{'Favored A_L':>13}{'fixed optimum':>15}"
              f"{'VAP (ours)':>12}{'VAP (thesis)':>14}"]
    for sc, got in scs.items():
        t = got["table_2_3"]
        lines.append(f"{SCENARIO_NAMES[sc]:<18}{_pct(t['faults']):>8}{_f(t['time_per_item']) + 's':>15}"
                     f"{t['favoured_a_l']:>13}{got['fixed_optimum']:>15}{got['vap']['local']['choice']:>12}"
                     f"{got['vap']['thesis']['choice']:>14}")
        p = pub[sc]
        lines.append(f"{'  thesis':<18}{_pct(p['vap_faults']):>8}{str(p['vap_time']) + 's':>15}{p['favoured']:>13}"
                     f"{p['favoured']:>15}{'-':>12}{'-':>14}")
    lines += ["", "VAP ranking (measured autonomous success, best first) and its ladder as hand-set A_L:"]
    for sc, got in scs.items():
        for rule in ("local", "thesis"):
            v = got["vap"][rule]
            rungs = ", ".join(f"{r['a_l']} ({_pct(r['failure'])}, {_f(r['time'])}s)" for r in v["rungs"])
            lines.append(f"  {SCENARIO_NAMES[sc]:<10} {rule + ' counting:':<17} {' > '.join(v['ranking'])}; "
                         f"rungs {rungs}")
    lines.append("  (per rung: the hand-set level, the predicted one-pass failure and time)")
    return "\n".join(lines)


def plot_chapter2(summary: dict, path: str | os.PathLike) -> str:
    """Fig. 2.9's content: completion time (left panel, error bars the standard deviation) and
    failure rate (right panel) over A_L, one colour per scenario, the thesis' published values dotted.

    Parameters
    ----------
    summary : dict
        ``run_chapter2(...).summary``.
    path : path
        The image file (its extension sets the format).

    Returns
    -------
    str
        ``path``.
    """
    from vaplan._files import save_figure
    from vaplan.plots import pyplot
    from vaplan.sim.picking.ch2_worlds import SCENARIO_NAMES

    plt = pyplot()
    colours = {"single": "tab:red", "multi": "tab:green", "cluttered": "tab:blue"}
    xs = list(range(1, 7))
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(9.6, 4.0), dpi=110)
    for sc, got in summary["scenarios"].items():
        c = colours[sc]
        t = [got["table_2_1"][str(a)]["time"] for a in xs]
        sd = [(got["table_2_1"][str(a)]["variance"] or 0.0) ** 0.5 for a in xs]
        ax.errorbar(xs, t, yerr=sd, fmt="o-", color=c, capsize=3, label=f"{SCENARIO_NAMES[sc]}")
        ax.plot(xs, summary["published"][sc]["time"], "x:", color=c, alpha=0.6, label=f"{SCENARIO_NAMES[sc]}, thesis")
        ax2.plot(xs, [100 * got["table_2_2"][str(a)] for a in xs], "o-", color=c, label=f"{SCENARIO_NAMES[sc]}")
        ax2.plot(xs, [100 * f for f in summary["published"][sc]["failure"]], "x:", color=c, alpha=0.6,
                 label=f"{SCENARIO_NAMES[sc]}, thesis")
    for a, title, unit in ((ax, "Table 2.1: completion time (error bars: s.d.)", "completion time (s)"),
                           (ax2, "Table 2.2: failure rate", "failure rate (%)")):
        a.set_xlabel("A_L (1 full autonomy ... 6 the user sets XY and yaw)")
        a.set_ylabel(unit)
        a.set_xticks(xs)
        a.set_title(title, fontsize=9)
        a.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"Ch. 2 fixed-mode trials in the simulated cell (M={summary['operators']}, N={summary['trials']}; "
                 "crosses, dotted: the thesis)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return os.fspath(path)
