"""Analysis commands: ``sensitivity``, ``uncertainty``, ``diagnostics``, ``report``."""

from __future__ import annotations

import argparse
import json
import math
import sys

from vaplan.errors import InputError

__all__ = ["register"]


def _load(path: str):
    from vaplan.model import load_task

    return load_task(path)


def _print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2) + "\n")


def _console():
    from rich.console import Console

    return Console(highlight=False)


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.4g}"


# -- sensitivity ----------------------------------------------------------------------------------
def _sensitivity(args) -> int:
    from vaplan.analysis.sensitivity import handover_threshold, sensitivity, tornado_plot

    task = _load(args.file)
    if args.handover:
        try:
            th = handover_threshold(task, args.handover)
        except Exception as exc:
            from vaplan.errors import VaplanError

            if isinstance(exc, VaplanError):
                raise InputError(str(exc), source=args.file, place="--handover") from None
            raise
        if args.json:
            _print_json(th.to_dict())
        else:
            if th.threshold is None:
                print(f"{th.path}: no value in range makes the optimum run {th.subtask} autonomously")
            else:
                print(f"{th.path}: {_fmt(th.value)} -> {_fmt(th.threshold)} (change {_fmt(th.change)}) "
                      f"before {th.subtask} runs autonomously; plan then: {', '.join(th.plan) or '(all manual)'}")
        return 0
    res = sensitivity(task)
    if args.plot:
        fig = tornado_plot(res, top=args.top)
        fig.savefig(args.plot, dpi=120)
    if args.json:
        _print_json(res.to_dict())
        return 0
    from rich.table import Table

    con = _console()
    con.print(f"optimal plan (exact): {', '.join(res.plan) or '(all manual)'}; VAP+ optimal level {res.optimal_level}")
    table = Table(title="most sensitive parameters (smallest relative change that flips the plan)")
    for col in ("parameter", "value", "low", "high", "margin"):
        table.add_column(col, justify="left" if col == "parameter" else "right")
    for p in res.ranking()[: args.top]:
        table.add_row(p.path, _fmt(p.value), _fmt(p.low), _fmt(p.high), f"{100 * p.relative_margin:.3g} %")
    con.print(table)
    return 0


def _uncertainty(args) -> int:
    from vaplan.analysis.uncertainty import uncertainty

    if args.samples < 1:
        raise InputError("must be >= 1", source=args.file, place="--samples")
    task = _load(args.file)
    res = uncertainty(task, samples=args.samples, seed=args.seed)
    if args.json:
        _print_json(res.to_dict())
        return 0
    for row in res.to_dict()["levels"]:
        print(f"level {row['level']:2d}: median {_fmt(row['median'])} [{_fmt(row['low'])}, {_fmt(row['high'])}]"
              f"  P(optimal) {row['p_optimal']:.3f}")
    if res.expected_regret is not None:
        print(f"expected regret of the point-estimate optimum: {_fmt(res.expected_regret)}")
    return 0


# -- diagnostics ----------------------------------------------------------------------------------
def _operator_files(paths) -> dict:
    import pathlib

    out = {}
    for p in paths or ():
        out[pathlib.Path(p).stem] = _load(p)
    return out


def _diagnostics(args) -> int:
    from vaplan.analysis.diagnostics import diagnostics, plot_fh

    task = _load(args.file)
    diag = diagnostics(task, operators=_operator_files(args.operators), store=args.store, spread=args.spread,
                       degree=args.degree, direction=args.direction)
    if args.plot:
        plot_fh(diag, args.plot)
    if args.json:
        _print_json(diag.to_dict())
        return 0
    print_diagnostics(diag, _console())
    return 0


def print_diagnostics(diag, con) -> None:
    """Tables 5.5 and 5.6 (layouts of the thesis) and the verdicts, on a rich console."""
    from rich.table import Table

    con.print(f"[b]{diag.task}[/b]: the thesis' optimality heuristics (Ch. 3.4); greedy order "
              f"{' '.join(diag.order)}; delta-mu from {diag.spread_source} ({diag.spread})")
    t = Table(title="f_H points (Eq. 3.26/3.31), envelope f'_H and reductions r_j (Eq. 3.37-3.39)")
    for c in ("j", "subtask", "mu(A_j)", "mu(M_j)", "fit f_H", "delta-mu(M_j)", "operators", "f'_H", "r_j"):
        t.add_column(c, justify="right")
    for p in diag.points:
        t.add_row(str(p.j), p.subtask, _fmt(p.mu_a), _fmt(p.mu_m), _fmt(p.fit), _fmt(p.delta_mu), str(p.operators),
                  _fmt(p.envelope), _fmt(p.r))
    con.print(t)
    t = Table(title="Eq. 3.36 per level (Table 5.5 layout)")
    for c in ("A_L", "subtask", "mu'", "mu ln(f_H) int delta-mu", "difference"):
        t.add_column(c, justify="right")
    for r in diag.eq336:
        mark = " *" if diag.eq336_level == r.level else ""
        t.add_row(str(r.level), r.subtask, _fmt(r.mu_prime), _fmt(r.rhs), _fmt(r.difference) + mark)
    con.print(t)
    con.print(f"mu' monotone: {'yes' if diag.mu_prime_monotone else 'no'}; closest to equality at level "
              f"{diag.eq336_level if diag.eq336_level is not None else '- (no operator spread)'}")
    t = Table(title=f"robustness, Eq. 3.44/3.45 (Table 5.6 layout; mu(P) = {_fmt(diag.plan_cost)})")
    for c in ("j", "subtask", "mu(M_j)", "(1 - r_j)/r_j", "sum mu(M)/mu(P)", "Eq. 3.44"):
        t.add_column(c, justify="right")
    for r in diag.robustness:
        t.add_row(str(r.j), r.subtask, _fmt(r.mu_m), _fmt(r.odds), _fmt(r.ratio),
                  "-" if r.holds is None else ("holds" if r.holds else "fails"))
    con.print(t)
    if diag.reductions:
        con.print(f"Eq. 3.45: {_fmt(diag.lhs_345)} < {_fmt(diag.rhs_345)} ? {diag.verdict} "
                  f"({diag.reductions} reduction(s), envelope {diag.direction})")
    else:
        con.print(f"f_H is monotone ({diag.direction}); no reduction needed")
    lv = diag.levels
    con.print(f"VAP+ optimal level {lv.optimal_level} (E = {_fmt(lv.levels[lv.optimal_level].expected_cost)}); "
              f"exact optimum E = {_fmt(diag.optimum.expected_cost)} ({diag.optimum.method}), greedy gap "
              f"{_fmt(diag.greedy_gap)}")
    for note in diag.disagreements:
        con.print(f"[yellow]disagreement:[/yellow] {note}")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sensitivity", help="optimality intervals of every parameter (thesis 7.3)",
                       description="For every parameter, the widest interval around its value over which the "
                                   "exact optimal plan stays optimal when only that parameter changes.")
    p.add_argument("file", help="task file (vaplan/1)")
    p.add_argument("--json", action="store_true", help='print {"plan", "optimal_level", "parameters"} as JSON')
    p.add_argument("--plot", metavar="PNG", help="write a tornado plot")
    p.add_argument("--top", type=int, default=15, help="rows in the table and the plot (default 15)")
    p.add_argument("--handover", metavar="PATH",
                   help="how far must this parameter improve before the optimum runs its subtask autonomously?")
    p.set_defaults(handler=_sensitivity)

    u = sub.add_parser("uncertainty", help="Monte Carlo over the fitted posteriors (p_ci, n, cost_ci)",
                       description="Sample parameters from their posteriors and report credible bands per level, "
                                   "P(level optimal), P(plan optimal) and the expected regret.")
    u.add_argument("file", help="task file (vaplan/1) with fitted annotations")
    u.add_argument("--samples", type=int, default=2000)
    u.add_argument("--seed", type=int, default=0)
    u.add_argument("--json", action="store_true")
    u.set_defaults(handler=_uncertainty)

    d = sub.add_parser("diagnostics", help="the thesis' optimality heuristics: f_H, Eq. 3.36, Eq. 3.44/3.45",
                       description="f_H points in the greedy order and their fit (Fig. 5.2), Eq. 3.36 per level "
                                   "(Table 5.5), the envelope f'_H with reductions r_j and the robustness condition "
                                   "(Table 5.6), compared with the exact optimum. These are the thesis' "
                                   "heuristics; see docs/analysis.md for the discrete definitions.")
    d.add_argument("file", help="task file (vaplan/1)")
    d.add_argument("--store", metavar="S", help="trial store (path or URL) for delta-mu across operators")
    d.add_argument("--operators", nargs="+", metavar="FILE", help="one fitted task file per operator")
    d.add_argument("--spread", choices=("std", "range"), default="std", help="delta-mu: sample std or max - min")
    d.add_argument("--degree", type=int, default=2, help="degree of the f_H fit (default 2)")
    d.add_argument("--direction", choices=("auto", "non-increasing", "non-decreasing"), default="auto",
                   help="monotonicity the envelope f'_H enforces")
    d.add_argument("--json", action="store_true")
    d.add_argument("--plot", metavar="PNG", help="write the f_H plot (Fig. 5.2 style)")
    d.set_defaults(handler=_diagnostics)
