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
