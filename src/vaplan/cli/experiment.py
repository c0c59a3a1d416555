"""``vaplan experiment bin-picking``, ``disinfection`` and ``chapter2``: the thesis' Ch. 6, Ch. 5 and
Ch. 2 experiments in the simulated cells."""

from __future__ import annotations

import json
import os
import sys

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("experiment", help="run an end-to-end experiment in a simulated cell")
    sub = p.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    b = sub.add_parser("bin-picking", help="Ch. 6 bin picking in the MuJoCo cell: trials, fit, plan, validate")
    b.add_argument("--condition", choices=("uncluttered", "cluttered"), required=True,
                   help="the cell's condition (required)")
    b.add_argument("--operators", type=int, default=3, metavar="M", help="simulated operators (default 3)")
    b.add_argument("--trials", type=int, default=5, metavar="N", help="trials per operator and phase (default 5)")
    b.add_argument("--out", required=True, metavar="DIR", help="output directory")
    b.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    b.add_argument("--workers", type=int, default=None, help="worker processes (default min(2, CPUs))")
    b.add_argument("--no-chapter2", action="store_true", help="skip the Ch. 2 VAP experiment")
    b.add_argument("--quiet", action="store_true", help="no progress bars (they are drawn only on a terminal)")
    b.add_argument("--json", action="store_true", help="print the summary as JSON on stdout (default: text)")
    b.add_argument("--max-restarts", type=int, default=None, metavar="R",
                   help="restarts per trial before it ends as an abort (default 10)")
    b.set_defaults(handler=_bin_picking)
    d = sub.add_parser("disinfection", help="Ch. 5 door-handle disinfection in the MuJoCo cell: data, fit, plan, validate")
    d.add_argument("--operators", type=int, default=None, metavar="M",
                   help="simulated operators (default 3; 1 with --contexts)")
    d.add_argument("--trials", type=int, default=None, metavar="N",
                   help="trials per operator and phase (default 3; with --contexts: rounds of each data plan per "
                        "scene, default 1)")
    d.add_argument("--out", required=True, metavar="DIR", help="output directory")
    d.add_argument("--operator-set", choices=("average", "low"), default="average",
                   help="the main run's operators (default average; the low performer also runs)")
    d.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    d.add_argument("--workers", type=int, default=None, help="worker processes (default min(2, CPUs))")
    d.add_argument("--perturb", metavar="NODE", default=None,
                   help="glare on NODE's autonomous module from half-way: fixed plan vs adaptive re-planning "
                        "(default: no perturbation)")
    d.add_argument("--contexts", action="store_true",
                   help="clear vs glare scenes: the context-blind plan against the context-aware one (the scene "
                        "classifier picks each trial's plan), predicted vs measured, and the value of scene analysis")
    d.add_argument("--validation", type=int, default=None, metavar="V",
                   help="with --contexts: validation trials per operator and policy (default 4)")
    d.add_argument("--quiet", action="store_true", help="no progress bars (they are drawn only on a terminal)")
    d.add_argument("--json", action="store_true", help="print the summary as JSON on stdout (default: text)")
    d.set_defaults(handler=_disinfection)
    c = sub.add_parser("chapter2", help="Ch. 2 VAP picking: single, multi and cluttered scenarios, six hand-set "
                                         "levels, operators choosing A_L (Tables 2.1-2.3)")
    c.add_argument("--operators", type=int, default=2, metavar="M", help="simulated operators (default 2)")
    c.add_argument("--trials", type=int, default=2, metavar="N",
                   help="trials per operator at each level, and chosen-level trials per operator (default 2)")
    c.add_argument("--out", required=True, metavar="DIR", help="output directory")
    c.add_argument("--scenarios", default="single,multi,cluttered", metavar="LIST",
                   help="comma-separated scenarios (default single,multi,cluttered)")
    c.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    c.add_argument("--workers", type=int, default=None, help="worker processes (default min(2, CPUs))")
    c.add_argument("--quiet", action="store_true", help="no progress bar (it is drawn only on a terminal)")
    c.add_argument("--json", action="store_true", help="print the summary as JSON on stdout (default: the tables)")
    c.set_defaults(handler=_chapter2)


def _bin_picking(args) -> int:
    from vaplan.sim.picking.pick_experiment import print_progress, run_experiment

    res = run_experiment(args.condition, operators=args.operators, trials=args.trials, out=args.out,
                         seed=args.seed, workers=args.workers, chapter2=not args.no_chapter2,
                         progress=None if args.quiet or not sys.stderr.isatty() else print_progress,
                         **({} if args.max_restarts is None else {"max_restarts": args.max_restarts}))
    return _print_summary(args, res.summary, res.summary["condition"])


def _disinfection(args) -> int:
    from vaplan.errors import InputError
    from vaplan.sim.disinfection.door_experiment import print_progress, run_experiment

    if args.contexts:
        return _disinfection_contexts(args)
    if args.validation is not None:
        raise InputError("--validation is for --contexts", place="--validation")
    args.operators = 3 if args.operators is None else args.operators
    args.trials = 3 if args.trials is None else args.trials
    res = run_experiment(operators=args.operators, trials=args.trials, out=args.out, operator_set=args.operator_set,
                         seed=args.seed, workers=args.workers, perturb=args.perturb,
                         progress=None if args.quiet or not sys.stderr.isatty() else print_progress)
    return _print_summary(args, res.summary, f"disinfection ({res.summary['operator_set']})")


def _progress_bar(show: bool):
    """A rich progress bar on stderr (``show``: drawn) and its ``progress(label, done, total)``."""
    from contextlib import contextmanager

    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    @contextmanager
    def bar():
        with Progress(TextColumn("{task.description:<34}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      TimeRemainingColumn(), console=Console(stderr=True), disable=not show, transient=True) as p:
            job = p.add_task("trials", total=None)

            def progress(label, done, total):
                p.update(job, description=label, completed=done, total=total)

            yield progress

    return bar()


def _disinfection_contexts(args) -> int:
    from vaplan.cli._output import print_json, written
    from vaplan.errors import InputError
    from vaplan.sim.disinfection.door_contexts import contexts_table, run_contexts

    if args.perturb is not None:
        raise InputError("--perturb is not for --contexts (the glare is the scene there)", place="--perturb")
    with _progress_bar(not args.quiet and sys.stderr.isatty()) as progress:
        res = run_contexts(operators=1 if args.operators is None else args.operators,
                           trials=1 if args.trials is None else args.trials,
                           validation=4 if args.validation is None else args.validation, out=args.out,
                           operator_set=args.operator_set, seed=args.seed, workers=args.workers, progress=progress)
    written(os.path.join(args.out, ""), "summary.json, fitted_contexts.yaml and trials.db")
    if args.json:
        print_json(json.loads(json.dumps(res.summary, default=float)))
        return 0
    print(contexts_table(res.summary))
    return 0


def _chapter2(args) -> int:
    from vaplan.cli._output import print_json, written
    from vaplan.sim.picking.ch2_experiment import run_chapter2
    from vaplan.sim.picking.ch2_report import chapter2_tables

    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    with _progress_bar(not args.quiet and sys.stderr.isatty()) as progress:
        res = run_chapter2(operators=args.operators, trials=args.trials, out=args.out, scenarios=scenarios,
                           seed=args.seed, workers=args.workers, progress=progress)
    written(os.path.join(args.out, ""), "summary.json, chapter2.png and trials.db")
    if args.json:
        print_json(json.loads(json.dumps(res.summary, default=float)))
        return 0
    print(chapter2_tables(res.summary))
    return 0


def _print_summary(args, s: dict, label: str) -> int:
    """An experiment's summary: its JSON with ``--json``, else the optimal level, the average error and
    one line per level."""
    from vaplan.cli._output import plain, print_json, written

    written(os.path.join(args.out, ""), "summary.json, report.html and the run's data")
    if args.json:
        print_json(json.loads(json.dumps(s, default=float)))
        return 0
    err = s["average_error"]
    print(f"{label}: optimal level {s['optimal_level']}, average error "
          f"{'n/a' if err is None else f'{100 * err:+.1f}%'}")
    for row in s["levels"]:
        print("  " + "; ".join(f"{k} {plain(v)}" for k, v in row.items()) if isinstance(row, dict) else f"  {plain(row)}")
    return 0
