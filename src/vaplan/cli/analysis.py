"""Analysis commands: ``sensitivity``, ``uncertainty``, ``diagnostics``, ``report``."""

from __future__ import annotations

import argparse
import json
import math
import sys

from vaplan._checks import check_int
from vaplan.cli._output import add_wide, plural, print_rows, printable, written
from vaplan.errors import InputError

__all__ = ["register"]


def _load(path: str):
    from vaplan.cli._tasks import load_task_file

    return load_task_file(path)


def _print_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, indent=2) + "\n")


def _console(args):
    from vaplan.cli._output import console

    return console(wide=getattr(args, "wide", False))


def _fmt(x) -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.4g}"


def _add_dask(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("scale-out (Dask)", "Without these options the jobs run in this process, one after "
                             "the other (no Dask start-up); any of them runs them on Dask.")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the jobs on an existing Dask cluster (e.g. tcp://10.0.0.5:8786)")
    g.add_argument("--local", choices=("threads", "processes", "sync"), default=None,
                   help="run the jobs on a local Dask cluster of threads or processes, or sync: one after "
                        "the other on one core (default: in this process, without Dask; threads with "
                        "--workers); processes start only when the jobs measured here say they pay off, "
                        "and this process computes while they start")
    g.add_argument("--workers", type=int, default=None,
                   help="local Dask workers (default one per core when --local is given)")


def _dask_requested(args) -> bool:
    return bool(args.scheduler) or args.local is not None or args.workers is not None


def _run(args, progress=None) -> dict:
    """The scale-out options of :mod:`vaplan.analysis.sweep` for the parsed arguments (``local=None``:
    in this process). Local process workers start only when they pay off, and this process computes
    while they start (``start="auto"``, :func:`vaplan.parallel.imap`)."""
    local = (args.local or "threads") if _dask_requested(args) else None
    return {"scheduler": args.scheduler, "local": local, "workers": args.workers, "progress": progress,
            "start": "auto"}


class _Bar:
    """A rich progress bar on stderr (quiet when stderr is not a terminal unless forced)."""

    def __init__(self, label: str, total: int, *, enabled: bool | None = None):
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        console = Console(stderr=True)
        self.enabled = console.is_terminal if enabled is None else enabled
        self.progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TimeElapsedColumn(), console=console, disable=not self.enabled, transient=True)
        self.label, self.total = label, total

    def __enter__(self):
        self.progress.start()
        self.task = self.progress.add_task(self.label, total=self.total)
        return self

    def __call__(self, done: int) -> None:
        self.progress.update(self.task, completed=done)

    def advance(self, label: str | None = None) -> None:
        self.progress.update(self.task, advance=1, description=label or self.label)

    def __exit__(self, *exc):
        self.progress.stop()


# -- sensitivity ----------------------------------------------------------------------------------
def _sensitivity(args) -> int:
    from vaplan.analysis.sensitivity import handover_threshold, sensitivity, tornado_plot
    from vaplan.cli.planner import _in_context

    task = _in_context(_load(args.file), args)
    if task.multimode:
        return _modes_sensitivity(args, task)
    if args.handover:
        try:
            handover = handover_threshold(task, args.handover)
        except Exception as exc:
            from vaplan.errors import VaplanError

            if isinstance(exc, VaplanError):
                raise InputError(str(exc), source=args.file, place="--handover") from None
            raise
        if args.json:
            _print_json(handover.to_dict())
        else:
            if handover.threshold is None:
                print(printable(f"{handover.path}: no value in range makes the optimum run {handover.subtask} autonomously"))
            else:
                print(printable(f"{handover.path}: {_fmt(handover.value)} -> {_fmt(handover.threshold)} (change {_fmt(handover.change)}) "
                                f"before {handover.subtask} runs autonomously; plan then: "
                                f"{', '.join(handover.plan or ()) or '(all manual)'}"))
        return 0
    if _dask_requested(args):
        from vaplan.analysis.sweep import sensitivity_jobs, sensitivity_sweep

        with _Bar("sensitivity", len(sensitivity_jobs(task))) as bar:
            res = sensitivity_sweep(task, **_run(args, bar))
    else:
        res = sensitivity(task)
    if args.plot:
        import matplotlib.pyplot as plt

        fig = tornado_plot(res, top=args.top)
        from vaplan._files import save_figure

        save_figure(fig, args.plot, dpi=120)
        plt.close(fig)
        written(args.plot, "tornado plot")
    from vaplan.analysis.sensitivity import flip_plans
    from vaplan.model import given_parameters

    given = given_parameters(args.file)
    shown = res.ranking()[: args.top]
    flips = {p.path: flip_plans(task, p) for p in shown}
    if args.json:  # the table's columns too: what each end is, the margin, the plans a flip leads to
        doc = res.to_dict()
        for p in doc["parameters"]:
            p["defaulted"] = p["path"] not in given
            if p["path"] in flips:
                p["flips_to"] = {side: None if plan is None else list(plan) for side, plan in flips[p["path"]].items()}
        _print_json(doc)
        return 0
    console = _console(args)

    def end(p, side):
        kind = p.end(side)
        if kind != "flip":
            return kind
        plan = flips[p.path][side]
        return "flip: ?" if plan is None else f"flip to {', '.join(plan) or '(all manual)'}"

    def margin(p):
        rel = "" if p.value == 0 else f" ({100 * p.relative_margin:.3g} %)"
        return f"{_fmt(p.margin)}{rel}"

    console.print(f"optimal plan (exact): {', '.join(res.plan) or '(all manual)'}; VAP+ optimal level {res.optimal_level}",
                  markup=False)
    rows = [(p.path + (" (default)" if p.path not in given else ""), _fmt(p.value), _fmt(p.low), end(p, "low"),
             _fmt(p.high), end(p, "high"), margin(p)) for p in shown]
    print_rows(console, "most sensitive parameters: the smallest change that flips the exact optimum (relative to the "
                    "value; absolute for a value of 0)",
               ("parameter", "value", "low", "at low", "high", "at high", "margin"), rows, left=(0, 3, 5))
    can = len(res.ranking())
    never = len(res.parameters) - can
    notes = []
    if can > len(shown):
        notes.append(f"{len(shown)} of the {plural(can, 'parameter')} that can flip the plan shown (--top N for more)")
    if never:
        notes.append(f"{plural(never, 'parameter')} never flip{'s' if never == 1 else ''} the plan within "
                     f"{'its' if never == 1 else 'their'} range and {'is' if never == 1 else 'are'} not shown "
                     "(all are in --json)")
    if any(p.path not in given for p in shown):
        notes.append("(default): not written in the file, the format's default value")
    for note in notes:
        console.print(note, markup=False)
    return 0


def _modes_sensitivity(args, task) -> int:
    """``vaplan sensitivity`` on a file with modes of its own: every level's and the optimum's slopes."""
    from vaplan.analysis._modes_sensitivity import modes_handover, modes_sensitivity
    from vaplan.errors import VaplanError

    if args.handover:
        try:
            h = modes_handover(task, args.handover)
        except VaplanError as exc:
            raise InputError(str(exc), source=args.file, place="--handover") from None
        if args.json:
            _print_json(h)
        elif h["threshold"] is None:
            print(printable(f"{h['path']}: no value in range makes the optimum run {h['subtask']} at degree 1"))
        else:
            print(printable(f"{h['path']}: {_fmt(h['value'])} -> {_fmt(h['threshold'])} (change {_fmt(h['change'])}) "
                            f"before {h['subtask']} runs at degree 1; plan then: "
                            f"{', '.join(f'{k}={v}' for k, v in h['modes'].items())}"))
        return 0
    try:
        if _dask_requested(args):
            from vaplan.analysis._modes_sensitivity import modes_sensitivity_sweep, modes_sweep_jobs

            with _Bar("sensitivity", len(modes_sweep_jobs(task))) as bar:
                res = modes_sensitivity_sweep(task, **_run(args, bar))
        else:
            res = modes_sensitivity(task)
    except VaplanError as exc:
        raise InputError(str(exc), source=args.file, place="modes") from None
    if args.plot:
        if res.intervals is None:
            raise InputError("--plot draws the optimality intervals, and this file has too many plans for them",
                             source=args.file, place="--plot")
        import matplotlib.pyplot as plt

        from vaplan._files import save_figure
        from vaplan.analysis.sensitivity import tornado_plot

        fig = tornado_plot(res, top=args.top)
        save_figure(fig, args.plot, dpi=120)
        plt.close(fig)
        written(args.plot, "tornado plot")
    if args.json:
        _print_json(res.to_dict())
        return 0
    console = _console(args)
    plan = res.optimum.modes
    console.print(f"optimal plan (exact): {', '.join(f'{s}={m}' for s, m in plan.items()) or '(no choice)'}; "
                  f"optimal level {res.optimal_level}", markup=False)

    def slope(ps):
        if math.isclose(ps.slope_low, ps.slope_high, rel_tol=1e-9, abs_tol=1e-12) or not math.isfinite(ps.slope_high):
            return _fmt(ps.slope_high)
        return f"{_fmt(ps.slope_low)} / {_fmt(ps.slope_high)}"

    order = sorted(range(len(res.optimum.parameters)),
                   key=lambda i: -max(max(abs(p.parameters[i].slope_low), abs(p.parameters[i].slope_high))
                                      for p in res.plans))
    shown = [i for i in order if any(p.parameters[i].slope_low or p.parameters[i].slope_high for p in res.plans)]
    rows = [(res.optimum.parameters[i].path, _fmt(res.optimum.parameters[i].value),
             *(slope(p.parameters[i]) for p in res.plans)) for i in shown[: args.top]]
    print_rows(console, "dE/dparameter of each plan (left / right where they differ), steepest first",
               ("parameter", "value", *(p.name for p in res.plans)), rows, left=(0,))
    if len(shown) > args.top:
        console.print(f"{args.top} of the {plural(len(shown), 'parameter')} with a slope shown (--top N for more)",
                      markup=False)
    if res.intervals is None:
        console.print("optimality intervals: not computed (more plans than the intervals compare)", markup=False)
        return 0

    def end(p, side):
        kind = p.end(side)
        if kind != "flip":
            return kind
        to = res.flips_to(p.path).get(side)
        return "flip: ?" if to is None else "flip to " + ", ".join(f"{k}={v}" for k, v in to.items() if plan.get(k) != v)

    ranked = res.ranking()[: args.top]
    rows = [(p.path, _fmt(p.value), _fmt(p.low), end(p, "low"), _fmt(p.high), end(p, "high"), _fmt(p.margin))
            for p in ranked]
    print_rows(console, "most sensitive parameters: the smallest change that flips the exact optimum over every plan",
               ("parameter", "value", "low", "at low", "high", "at high", "margin"), rows, left=(0, 3, 5))
    return 0


def _uncertainty(args) -> int:
    from vaplan.analysis.uncertainty import uncertainty

    check_int(args.samples, "samples", low=1, source=args.file, place="--samples")
    check_int(args.chunk, "chunk", low=1, source=args.file, place="--chunk")
    task = _load(args.file)
    if not _has_posteriors(task):
        import sys

        print(f"warning: {args.file}: no fitted annotations (n, p_ci, cost_ci): its numbers are taken as exact, "
              "so the bands have zero width and P(optimal) is 0 or 1; fit it from trials first (vaplan fit)",
              file=sys.stderr)
    if _dask_requested(args):
        from vaplan.analysis.sweep import monte_carlo

        with _Bar("Monte Carlo", -(-args.samples // args.chunk)) as bar:
            res = monte_carlo(task, samples=args.samples, chunk=args.chunk, seed=args.seed, keep_samples=False,
                              **_run(args, bar))
    else:
        res = uncertainty(task, samples=args.samples, seed=args.seed)
    if args.json:
        _print_json(res.to_dict())
        return 0
    for row in res.to_dict()["levels"]:
        print(f"level {row['level']:2d}: median {_fmt(row['median'])} [{_fmt(row['low'])}, {_fmt(row['high'])}]"
              f"  P(optimal) {row['p_optimal']:.3f}")
    plans = res.to_dict().get("plans")
    if plans is None:
        print("P(plan optimal): not computed (subtasks label several nodes; the exact optimum per sample is skipped)")
    for plan in plans or []:
        if "modes" in plan:  # a task with modes of its own
            print(f"P(plan optimal) {plan['p_optimal']:.3f}: "
                  f"{', '.join(f'{s}={m}' for s, m in plan['modes'].items())}")
            continue
        auto = ", ".join(plan["autonomous"]) or "(all manual)"
        print(f"P(plan optimal) {plan['p_optimal']:.3f}: autonomous {{{auto}}}")
    if res.expected_regret is not None:
        print(f"expected regret of the point-estimate optimum: {_fmt(res.expected_regret)}")
    return 0


def _has_posteriors(task) -> bool:
    """Whether any mode, group or outcome carries a fitted annotation the sampler draws from."""
    keys = ("n", "p_ci", "cost_ci", "failure_cost_ci")
    for n in task.nodes.values():
        for m in n.modes.values():
            if any(k in m.annotations for k in keys):
                return True
            for g in m.groups:
                if any(k in g.annotations for k in keys) or any(
                        any(k in o.annotations for k in keys) for o in g.outcomes):
                    return True
    return False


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
        written(args.plot, "f_H plot")
    if args.json:
        _print_json(diag.to_dict())
        return 0
    print_diagnostics(diag, _console(args))
    return 0


def print_diagnostics(diag, console) -> None:
    """Tables 5.5 and 5.6 (layouts of the thesis) and the verdicts, on a rich console."""
    from vaplan.cli._output import escape

    console.print(f"[b]{escape(diag.task)}[/b]: the thesis' optimality heuristics (Ch. 3.4); greedy order "
                  f"{escape(' '.join(diag.order))}; delta-mu from {diag.spread_source} ({diag.spread})")
    print_rows(console, "f_H points (Eq. 3.26/3.31), envelope f'_H and reductions r_j (Eq. 3.37-3.39)",
               ("j", "subtask", "mu(A_j)", "mu(M_j)", "fit f_H", "delta-mu(M_j)", "operators", "f'_H", "r_j"),
               [(p.j, p.subtask, _fmt(p.mu_a), _fmt(p.mu_m), _fmt(p.fit), _fmt(p.delta_mu), p.operators,
                 _fmt(p.envelope), _fmt(p.r)) for p in diag.points], labels=2, left=())
    print_rows(console, "Eq. 3.36 per level (Table 5.5 layout)",
               ("A_L", "subtask", "mu'", "mu ln(f_H) int delta-mu", "difference"),
               [(r.level, r.subtask, _fmt(r.mu_prime), _fmt(r.rhs),
                 _fmt(r.difference) + (" *" if diag.closest_level == r.level else "")) for r in diag.balance],
               labels=2, left=())
    closest = diag.closest_level if diag.closest_level is not None else f"- ({diag.closest_level_unknown})"
    console.print(f"mu' monotone: {'yes' if diag.mu_prime_monotone else 'no'}; closest to equality at level "
                  f"{escape(str(closest))}{' (*)' if diag.closest_level is not None else ''}")
    print_rows(console, f"robustness, Eq. 3.44/3.45 (Table 5.6 layout; mu(P) = {_fmt(diag.plan_cost)})",
               ("j", "subtask", "mu(M_j)", "(1 - r_j)/r_j", "sum mu(M)/mu(P)", "Eq. 3.44"),
               [(r.j, r.subtask, _fmt(r.mu_m), _fmt(r.odds), _fmt(r.ratio),
                 "-" if r.holds is None else ("holds" if r.holds else "fails")) for r in diag.robustness],
               labels=2, left=())
    if diag.reductions:
        console.print(f"Eq. 3.45: {_fmt(diag.robustness_lhs)} < {_fmt(diag.robustness_rhs)} ? {diag.verdict} "
                      f"({plural(diag.reductions, 'reduction')}, envelope {diag.direction})")
    else:
        console.print(f"f_H is monotone ({diag.direction}); no reduction needed")
    lv = diag.levels
    console.print(f"VAP+ optimal level {lv.optimal_level} (E = {_fmt(lv.levels[lv.optimal_level].expected_cost)}); "
                  f"exact optimum E = {_fmt(diag.optimum.expected_cost)} ({diag.optimum.method}), greedy gap "
                  f"{_fmt(diag.greedy_gap)}")
    for note in diag.disagreements:
        console.print(f"[yellow]disagreement:[/yellow] {escape(note)}")


# -- report ---------------------------------------------------------------------------------------
def _report(args) -> int:
    import pathlib

    from vaplan.analysis.report import STEPS, write_report

    check_int(args.samples, "samples", low=1, source=args.file, place="--samples")
    out = pathlib.Path(args.out)
    if not out.parent.exists():
        raise InputError("no such directory", source=str(out.parent), place="--out")
    if args.store and "://" not in args.store and not pathlib.Path(args.store).exists():
        raise InputError("no such trial store", source=args.store, place="--store")
    task = _load(args.file)
    run = {k: v for k, v in _run(args).items() if k != "progress"}
    with _Bar("report", len(STEPS)) as bar:
        res = write_report(task, out, store=args.store, samples=args.samples, seed=args.seed, top=args.top,
                           progress=lambda step: bar.advance(f"report: {step}"), run=run)
    print(res.html)
    for img in res.images:
        print(img)
    written(res.html, f"report (with {plural(len(res.images), 'figure')} beside it)")
    return 0


# -- sweep ----------------------------------------------------------------------------------------
def _sweep(args) -> int:
    from vaplan.analysis import sweep

    if args.samples:
        check_int(args.chunk, "chunk", low=1, source=args.files[0], place="--chunk")
    tasks = {f: _load(f) for f in args.files}
    out: dict = {}
    if args.grid:
        for f, t in tasks.items():
            grid = sweep.parse_grid(args.grid, source=f)
            try:
                for path in grid:
                    t.get(path)
            except Exception as exc:
                raise InputError(str(exc), source=f, place="--grid") from None
            n = 1
            for v in grid.values():
                n *= len(v)
            with _Bar(f"grid {f}", n) as bar:
                out.setdefault("grid", {})[f] = sweep.grid_sweep(t, grid, **_run(args, bar))
    if args.samples:
        for f, t in tasks.items():
            n = -(-args.samples // args.chunk)
            with _Bar(f"Monte Carlo {f}", n) as bar:
                res = sweep.monte_carlo(t, samples=args.samples, chunk=args.chunk, seed=args.seed,
                                        keep_samples=False, **_run(args, bar))
            out.setdefault("monte_carlo", {})[f] = res.to_dict()
    if args.store:
        first = args.files[0]
        rows = sweep.operator_plans(tasks[first], args.store, **_run(args))
        out["operators"] = [r.to_dict() for r in rows]
    if not (args.grid or args.samples or args.store):
        with _Bar("plans", len(tasks)) as bar:
            out["plans"] = [r.to_dict() for r in sweep.plans_sweep(tasks, **_run(args, bar))]
    if args.json:
        _print_json(out)
        return 0
    for key, val in out.items():
        if key in ("plans", "operators"):
            w = max([24, *(len(r["name"]) for r in val)])  # names are never cut
            print(f"{'task' if key == 'plans' else 'operator':<{w}} level  E(level)    optimum E   optimum plan")
            for r in val:
                print(printable(f"{r['name']:<{w}} {r['optimal_level']:>5}  {_fmt(r['level_cost']):>9}  "
                      f"{_fmt(r['optimum_cost']):>10}   {', '.join(r['optimum_plan']) or '(all manual)'}"))
        elif key == "grid":
            for f, rows in val.items():
                print(f"grid over {f}:")
                for r in rows:
                    vals = " ".join(f"{k}={_fmt(v)}" for k, v in r["values"].items())
                    if "error" in r:
                        print(printable(f"  {vals}: {r['error']}"))
                    else:
                        print(f"  {vals}: level {r['optimal_level']} E {_fmt(r['level_cost'])}; optimum "
                              f"{_fmt(r['optimum_cost'])} {{{', '.join(r['optimum_plan'])}}}")
        else:
            for f, d in val.items():
                print(f"Monte Carlo over {f} ({d['samples']} samples):")
                for row in d["levels"]:
                    print(f"  level {row['level']:2d}: median {_fmt(row['median'])} [{_fmt(row['low'])}, "
                          f"{_fmt(row['high'])}]  P(optimal) {row['p_optimal']:.3f}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sensitivity", help="optimality intervals of every parameter (thesis 7.3)",
                       description="For every parameter, the widest interval around its value over which the "
                                   "exact optimal plan stays optimal when only that parameter changes.")
    p.add_argument("file", help="task file (vaplan/1)")
    p.add_argument("--json", action="store_true", help='print {"plan", "optimal_level", "parameters"} as JSON')
    p.add_argument("--plot", metavar="PNG", help="write a tornado plot")
    p.add_argument("--top", type=int, default=15, help="rows in the table and the plot (default 15)")
    p.add_argument("--context", metavar="NAME",
                   help="under one of the file's contexts (its parameter changes; default: the file's values)")
    p.add_argument("--handover", metavar="PATH",
                   help="how far must this parameter improve before the optimum runs its subtask autonomously?")
    add_wide(p)
    _add_dask(p)
    p.set_defaults(handler=_sensitivity)

    u = sub.add_parser("uncertainty", help="Monte Carlo over the fitted posteriors (p_ci, n, cost_ci)",
                       description="Sample parameters from their posteriors and report credible bands per level, "
                                   "P(level optimal), P(plan optimal) and the expected regret.")
    u.add_argument("file", help="task file (vaplan/1) with fitted annotations")
    u.add_argument("--samples", type=int, default=2000, help="posterior samples")
    u.add_argument("--seed", type=int, default=0, help="random seed")
    u.add_argument("--json", action="store_true", help="print the result as JSON")
    u.add_argument("--chunk", type=int, default=2000, help="samples per Dask job (with --scheduler/--local)")
    _add_dask(u)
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
    d.add_argument("--json", action="store_true", help="print the diagnostics as JSON")
    d.add_argument("--plot", metavar="PNG", help="write the f_H plot (Fig. 5.2 style)")
    add_wide(d)
    d.set_defaults(handler=_diagnostics)

    r = sub.add_parser("report", help="one self-contained HTML report (levels, bands, f_H, Tables 5.5/5.6, tornado)",
                       description="Write one HTML page (PNGs embedded, also written beside it): the level table, "
                                   "the cost curve with credible bands and the global optimum, f_H and the "
                                   "Tables 5.5/5.6-style diagnostics, the tornado plot, and per-operator plans "
                                   "when a trial store is given.")
    r.add_argument("file", help="task file (vaplan/1)")
    r.add_argument("--out", required=True, metavar="HTML", help="the page to write (e.g. report.html)")
    r.add_argument("--store", metavar="S", help="trial store (path or URL): per-operator plans and delta-mu")
    r.add_argument("--samples", type=int, default=2000, help="posterior samples for the credible bands")
    r.add_argument("--seed", type=int, default=0, help="random seed")
    r.add_argument("--top", type=int, default=15, help="parameters in the tornado plot")
    _add_dask(r)
    r.set_defaults(handler=_report)

    w = sub.add_parser("sweep", help="plans of many task files, per-operator plans, grids, Monte Carlo (Dask)",
                       description="Independent planning jobs on Dask: without options, the plans of every FILE; "
                                   "--grid: plans over a parameter grid; --samples: chunked Monte Carlo; --store: "
                                   "per-operator plans (the first FILE fitted per operator). Local threads by "
                                   "default; --scheduler ADDRESS runs the same jobs on an existing cluster.")
    w.add_argument("files", nargs="+", metavar="FILE", help="task files (vaplan/1)")
    w.add_argument("--grid", action="append", metavar="PATH=V1,V2,...|PATH=LO:HI:N",
                   help="a parameter axis (repeat for a Cartesian grid)")
    w.add_argument("--samples", type=int, default=0, help="Monte Carlo samples per file")
    w.add_argument("--chunk", type=int, default=2000, help="Monte Carlo samples per job")
    w.add_argument("--seed", type=int, default=0, help="random seed")
    w.add_argument("--store", metavar="S", help="trial store: per-operator plans of the first FILE")
    w.add_argument("--json", action="store_true", help="print the results as JSON")
    _add_dask(w)
    w.set_defaults(handler=_sweep)
