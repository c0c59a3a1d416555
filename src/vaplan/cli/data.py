"""``vaplan trials import|export|synth``, ``vaplan fit`` and ``vaplan compare`` (trial data)."""

from __future__ import annotations

import argparse
import os
import sys

from vaplan._checks import reject
from vaplan.cli._output import plural, print_json, printable, written
from vaplan.errors import InputError

__all__ = ["register"]


def _warnings_to_stderr(handler):
    """Run a handler printing VaplanWarnings as ``warning: ...`` lines (whatever the filters)."""
    import functools
    import warnings

    from vaplan.errors import VaplanWarning

    @functools.wraps(handler)
    def run(args) -> int:
        with warnings.catch_warnings(record=True) as got:
            warnings.simplefilter("always", VaplanWarning)
            code = handler(args)
        for w in got:
            if issubclass(w.category, VaplanWarning):
                print(f"warning: {printable(w.message)}", file=sys.stderr)
            else:  # pragma: no cover - re-raise anything else as Python would
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        return code

    return run


def redact_url(url: str) -> str:
    """The store URL without its password (:func:`vaplan.data.store.redact_url`)."""
    from vaplan.data.store import redact_url as redact

    return redact(url)


def _where(items: list[str] | None) -> dict:
    from vaplan.data.store import WHERE_KEYS

    out: dict[str, list[str]] = {}
    for it in items or []:
        if "=" not in it:
            raise InputError(f"expected KEY=VALUE, got {it!r}", place="--where")
        k, v = it.split("=", 1)
        k = k.strip()
        if k not in WHERE_KEYS:
            raise InputError(f"unknown key {k!r} (one of {', '.join(WHERE_KEYS)})", place="--where")
        out.setdefault(k, []).append(v)
    return out


def _of_task(args, task):
    """Which trials a command uses: those of the task in hand (by its identity, the structure hash),
    or of ``--task-id``, or all with ``--all-tasks`` (trials whose task was never recorded are always
    used)."""
    if getattr(args, "all_tasks", False):
        return None
    if getattr(args, "task_id", None):
        return {"task_id": args.task_id}
    return task


def _task_events(store, args, task, where, **kw):
    """The events a task command uses (:func:`_of_task`) and which trials those are (or None)."""
    choice = _of_task(args, task)
    if choice is None:
        return store.events(where=where, **kw), None
    return store.events_of_task(choice, where, **kw)


def _say_selection(args, selection) -> None:
    """After a command succeeded: on stderr, how many trials of other tasks it skipped."""
    line = None if selection is None else selection.describe()
    if line:
        print(f"{args.command}: {line}", file=sys.stderr)


def _add_task_choice(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--all-tasks", action="store_true",
                   help="use the trials of every task in the store (default: only the trials recorded as "
                        "trials of this task -- the same graph, whatever its numbers -- and trials of "
                        "unknown task)")
    g.add_argument("--task-id", metavar="ID", help="use only the trials recorded with this task id")


def _task(path: str | None):
    if path is None:
        return None
    from vaplan.cli._tasks import load_task_file

    return load_task_file(path)


def _cmd_import(args) -> int:
    from vaplan.data import open_store
    from vaplan.data.io import import_files

    task = _task(args.task)
    with open_store(args.store) as store:
        summaries = import_files(store, args.files, task=task, fmt=args.format, topic=args.topic, progress=True,
                                 task_id=args.task_id, strict=args.strict)
    written(redact_url(args.store), plural(sum(s.added for s in summaries), 'event'))
    if args.json:
        print_json({"imports": [s.to_dict() for s in summaries]})
    else:
        for s in summaries:
            if s.skipped:
                had = f", when {s.rejected} row(s) were rejected" if s.rejected else ""
                print(printable(f"{s.file}: already imported (same content{had}); nothing added"))
                continue
            print(printable(f"{s.file}: {plural(s.rows, 'row')} read, {s.added} added, {plural(s.duplicates, 'duplicate')}, "
                  f"{s.rejected} rejected ({s.format})"))
            for r in s.rejects[: args.show_rejects]:
                print(printable(f"  {r.file}: row {r.row}: {r.reason}"))
            if len(s.rejects) > args.show_rejects:
                print(f"  ... {len(s.rejects) - args.show_rejects} more" + ("" if args.strict else " in the store's rejects table"))
    if task is None and args.task_id is None and any(s.added for s in summaries):
        print("note: imported without --task: these trials are recorded as of unknown task, which fit and "
              "compare use for any task (import with --task TASK.yaml to record it)", file=sys.stderr)
    rejected = sum(s.rejected for s in summaries)
    if args.strict and rejected:
        before = sum(s.rejected for s in summaries if s.skipped)
        why = [f"{rejected - before} row(s) rejected: nothing was imported"] if rejected > before else []
        if before:
            why.append(f"{before} row(s) were rejected when the file was first imported (they are in the store's "
                       f"rejects table){'' if why else '; nothing new was imported'}")
        raise InputError("; ".join(why), source=", ".join(s.file for s in summaries if s.rejected), place="--strict")
    return 0


def _cmd_export(args) -> int:
    from vaplan.data import open_store
    from vaplan.data.io import write_events

    with open_store(args.store, create=False) as store:
        events = store.events(where=_where(args.where))
    n = write_events(events, args.output, fmt=args.format)
    written(args.output, plural(n, "event"))
    return 0


def _cmd_synth(args) -> int:
    from vaplan.data import open_store, synth
    from vaplan.data.io import write_events

    task = _task(args.task)
    op_tasks = {}
    for it in args.operator_task or []:
        if "=" not in it:
            raise InputError(f"expected NAME=TASK.yaml, got {it!r}", place="--operator-task")
        name, path = it.split("=", 1)
        op_tasks[name] = _task(path)
    names = [s.strip() for s in args.operator_names.split(",")] if args.operator_names else None
    levels: str | list[int] | None = None
    if args.levels:
        if args.levels == "all":
            levels = "all"
        else:
            try:
                levels = [int(x) for x in args.levels.split(",")]
            except ValueError:
                raise InputError(f"expected 'all' or level numbers like 0,2,3, got {args.levels!r}", place="--levels") from None
    plan = [s.strip() for s in args.plan.split(",") if s.strip()] if args.plan is not None else None
    events = synth(
        task, trials=args.trials, operators=args.operators, seed=args.seed, levels=levels, plan=plan,
        cv=args.cv, skill_sd=args.skill_sd, learning=args.learning, retry_rate=args.retry_rate,
        recovery=args.recovery, condition=args.condition, operator_names=names, operator_tasks=op_tasks,
        trial_prefix=args.trial_prefix, decimals=args.decimals,
    )
    if args.store:
        with open_store(args.store) as store:
            s = store.add_table(events, file=f"<synth {os.path.basename(args.task)} seed={args.seed}>", format="synth",
                                task=task)
        written(redact_url(args.store), f"{plural(s.added, 'event')} (of {events.num_rows} generated)")
    if args.output:
        write_events(events, args.output)
        written(args.output, f"{plural(events.num_rows, 'event')} from {plural(args.trials, 'trial')}")
    if not args.store and not args.output:
        raise InputError("give -o FILE and/or --store S", place="trials synth")
    return 0


def _cmd_fit(args) -> int:
    from vaplan.data import open_store
    from vaplan.data.fit import FIT_COLUMNS, fit, fit_groups
    from vaplan.data.progress import stages
    from vaplan.model import write_task

    task = _task(args.skeleton)
    where = _where(args.where)
    columns = FIT_COLUMNS + tuple(b for b in args.by or () if b not in FIT_COLUMNS)
    opts = dict(attribution=args.attribution, retry_as_failure=args.retry_as_failure, min_n=args.min_n,
                level=args.credible, n_boot=args.bootstrap, seed=args.seed)
    if args.by and os.path.exists(args.output) and not os.path.isdir(args.output):
        reject(args.output, "", "a directory with --by", shown="a file", source=args.output, place="-o")
    # a bar on a terminal for long loads and fits (stages: loading, fitting [groups])
    with open_store(args.store, create=False) as store, stages(True, rows=store.count(where))[0] as bar:
        bar.stage(f"loading events from {os.path.basename(redact_url(args.store))}")
        events, selection = _task_events(store, args, task, where, columns=columns)
        if events.num_rows == 0:
            what = f"no events match --where {' '.join(args.where)}" if args.where else "the store holds no events"
            raise InputError(f"{what}: nothing to fit from", source=redact_url(args.store))
        if not args.by:
            bar.stage("fitting")
            res = fit(task, events, **opts)
        else:
            results = fit_groups(task, events, by=args.by, progress=bar, **opts)
    header = (
        f"Fitted by vaplan fit from {redact_url(args.store)} ({events.num_rows} events; attribution {args.attribution}"
        f"{', retry as failure' if args.retry_as_failure else ''}).\n"
        "p_ci: equal-tailed credible interval of the Beta(1 + k, 1 + n - k) posterior (uniform prior);\n"
        "cost_ci: percentile bootstrap of the mean; observed: false = skeleton value kept."
    )
    if args.where:
        header += f"\nwhere: {' '.join(args.where)}"
    _check_plausible(task, res.task if not args.by else results["all"].task, args.attribution, events)
    if not args.by:
        write_task(res.task, args.output, header=header)
        out = {"output": args.output, **res.to_dict()}
    else:
        os.makedirs(args.output, exist_ok=True)
        files = {}
        for name, group in results.items():
            path = os.path.join(args.output, f"{name}.yaml")
            write_task(group.task, path, header=header + f"\ngroup: {name}")
            files[name] = path
        out = {"output": args.output, "files": files}
    if selection is not None:
        out["trials"] = selection.to_dict()
    if args.by:
        for path in out["files"].values():
            written(path, f"fitted task (from {plural(events.num_rows, 'event')})")
    else:
        written(args.output, f"fitted task (from {plural(events.num_rows, 'event')})")
    if args.json:
        print_json(out)
    _say_selection(args, selection)
    return 0


#: ``fit`` warns when the fitted P(goal) under a plan of the skeleton's ladder is below this share of
#: the skeleton's P(goal) under that plan.
SUCCESS_COLLAPSE = 0.5


def _check_plausible(skeleton, fitted, attribution: str, events=None) -> None:
    """Warn when a fit looks degenerate: its optimal expected cost is under 1 % of the skeleton's
    (e.g. the thesis attribution, blaming every earlier module for a later fault, drives success
    probabilities towards 0 and with them E(start) towards 0), or its success probability under a
    plan of the skeleton's ladder has collapsed below :data:`SUCCESS_COLLAPSE` times the skeleton's
    (e.g. trials logged before the task file's failure transitions: their faults ended the trial,
    so the fit learns aborts where the file restarts)."""
    import warnings

    import vaplan
    from vaplan.errors import VaplanWarning

    ladder = vaplan.levels(skeleton)
    before = ladder.optimal.expected_cost
    after = vaplan.levels(fitted).optimal.expected_cost
    if before > 0 and after < 0.01 * before:
        low = min(((path, v) for path, v in fitted.parameters() if path.endswith(".p")), key=lambda kv: kv[1])
        why = (" -- the thesis attribution counts every execution before a fault as failed; try "
               "--attribution local") if attribution == "thesis" else ""
        warnings.warn(f"the fit looks degenerate: optimal E(start) = {after:.3g} against {before:.3g} in the "
                      f"skeleton, smallest p = {low[1]:.3g} at {low[0]}{why}", VaplanWarning, stacklevel=2)
    worst = None
    for lv in ladder.levels:
        fit_p = vaplan.expected_cost(fitted, lv.autonomous).success_probability
        if lv.success_probability > 0 and fit_p < SUCCESS_COLLAPSE * lv.success_probability:
            if worst is None or fit_p / lv.success_probability < worst[1] / worst[2]:
                worst = (lv.level, fit_p, lv.success_probability)
    if worst is None:
        return
    ended = ""
    if events is not None and events.num_rows:
        from vaplan.model import RECOVERY

        last: dict[str, str] = {}  # each trial's last execution (recovery rows are not executions)
        cols = (events.column(c).to_pylist() for c in ("trial_id", "mode", "result"))
        for tid, mode, res in zip(*cols, strict=True):
            if mode != RECOVERY:
                last[tid] = res
        faults = sum(r == "fault" for r in last.values())
        ended = f"; {faults} of {len(last)} trials end in a fault"
    warnings.warn(f"the fitted success probability collapses: P(goal) = {worst[1]:.3g} at level {worst[0]} against "
                  f"{worst[2]:.3g} in the task file{ended} -- were the trials logged with these failure "
                  "transitions (failure_to)?", VaplanWarning, stacklevel=2)


def _cmd_compare(args) -> int:
    from vaplan.data import open_store
    from vaplan.data.compare import compare, plot_compare

    task = _task(args.task)
    with open_store(args.store, create=False) as store:
        events, selection = _task_events(store, args, task, _where(args.where))
    res = compare(task, events)
    if not res.levels:
        why = "no events" if events.num_rows == 0 else "no events with a recorded autonomy level (column 'level')"
        raise InputError(f"{why}{' matching --where' if args.where and events.num_rows == 0 else ''}: nothing to "
                         "compare per level", source=redact_url(args.store))
    if args.plot:
        plot_compare(res, args.plot)
        written(args.plot, "cost curves")
    _say_selection(args, selection)
    if args.json:
        print_json(res.to_dict())
        return 0
    u = f" ({task.units})" if task.units else ""
    print(printable(f"{task.name}: predicted vs measured cost per autonomy level{u}"))
    print(f"{'level':>5}  {'pred.':>9}  {'meas.':>9}  {'n':>6}  {'s.e.':>7}  {'P(goal) pred./meas.':>19}")
    for r in res.levels:
        stderr_text = "-" if r.stderr is None else f"{r.stderr:.2f}"
        pred = f"{r.predicted:>9.2f}" if r.predicted != float("inf") else f"{'never':>9}"
        success_text = f"{r.success_probability:.3f}/{r.measured_success:.3f}"
        print(f"{r.level:>5}  {pred}  {r.measured:>9.2f}  {r.n:>6}  {stderr_text:>7}  {success_text:>19}")
    err = "n/a" if res.average_error is None else f"{100 * res.average_error:+.1f}%"
    print(f"Av. error: {err}   (mean of (measured - predicted) / measured)")
    if any(r.predicted == float("inf") for r in res.levels):
        print("never: the level never finishes (a loop it may not leave); left out of the Av. error")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    trials_parser = sub.add_parser("trials", help="import, export and synthesise trial logs", description="Trial logs and the trial store.")
    tsub = trials_parser.add_subparsers(dest="trials_command", metavar="SUBCOMMAND")
    tsub.required = True

    p = tsub.add_parser("import", help="import trial logs (CSV, JSON Lines, Parquet, ROS 1/ROS 2 bags) into a store")
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="log files (.csv, .jsonl, .parquet), ROS 1 bags (.bag) or rosbag2 bags")
    p.add_argument("--store", required=True, help="trials.db, sqlite:///trials.db or postgresql://...")
    p.add_argument("--task", "--skeleton", dest="task", help="check nodes/subtasks/modes/successors against this task")
    p.add_argument("--format", choices=("csv", "jsonl", "parquet", "rosbag"), help="default: from the file name")
    p.add_argument("--topic", default="/vaplan/events",
                   help="bag topic: vaplan_msgs/Event (ROS 1) or std_msgs/String JSON events (default /vaplan/events)")
    p.add_argument("--task-id", metavar="ID",
                   help="record the file's trials as trials of this task id (default with --task: its name "
                        "and content hash; without either: task unknown)")
    p.add_argument("--json", action="store_true", help="print the import summary as JSON")
    p.add_argument("--strict", action="store_true",
                   help="all or nothing: when any row of any file is rejected, import nothing and exit 2 "
                        "(default: import the valid rows, keep the rejects, exit 0)")
    p.add_argument("--show-rejects", type=int, default=20, metavar="N", help="rejects to list (default 20)")
    p.set_defaults(handler=_warnings_to_stderr(_cmd_import))

    p = tsub.add_parser("export", help="write stored events to CSV, Parquet or JSON Lines")
    p.add_argument("--store", required=True, help="trial store path or URL (required)")
    p.add_argument("-o", "--output", required=True, help="the file to write (.csv, .parquet, .jsonl; required)")
    p.add_argument("--format", choices=("csv", "parquet", "jsonl"), help="default: from the file name")
    p.add_argument("--where", action="append", metavar="KEY=VALUE", help="keep only events with this column value (repeatable; KEY one of the store's columns)")
    p.set_defaults(handler=_warnings_to_stderr(_cmd_export))

    p = tsub.add_parser("synth", help="synthetic trials sampled from a task file")
    p.add_argument("task", metavar="TASK", help="the task file to sample from (vaplan/1)")
    p.add_argument("--trials", type=int, required=True, help="number of trials (required)")
    p.add_argument("--operators", type=int, default=1, help="number of operators")
    p.add_argument("--operator-names", help="comma-separated names (default op1, op2, ...)")
    p.add_argument("--operator-task", action="append", metavar="NAME=TASK.yaml", help="an operator with its own task file")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--levels", help="'all' or comma-separated ladder levels (records level and plan)")
    p.add_argument("--plan", help="comma-separated autonomous subtasks for every trial")
    p.add_argument("--cv", type=float, default=0.3, help="coefficient of variation of Gamma durations (0.3)")
    p.add_argument("--skill-sd", type=float, default=0.0, help="sd of log operator skill (manual time factor)")
    p.add_argument("--learning", type=float, default=0.0, help="extra manual time/failure on trial 1, halving per trial")
    p.add_argument("--retry-rate", type=float, default=0.0, help="probability of a soft error per manual attempt")
    p.add_argument("--recovery", action="store_true", help="log a recovery row after each fault")
    p.add_argument("--condition", default="", help="condition label of every event (default empty)")
    p.add_argument("--trial-prefix", help="trial id prefix (default s<seed>-)")
    p.add_argument("--decimals", type=int, metavar="N",
                   help="log start/end rounded to N decimals, a clock's resolution (default: full precision)")
    p.add_argument("-o", "--output", help="write CSV/Parquet/JSONL")
    p.add_argument("--store", help="add the events to this store")
    p.set_defaults(handler=_warnings_to_stderr(_cmd_synth))

    p = sub.add_parser("fit", help="fit module probabilities and costs from trials", description="Fit a vaplan/1 task from trials.")
    p.add_argument("skeleton", metavar="TASK", help="the skeleton task file (structure and prior numbers)")
    p.add_argument("--store", required=True, help="trial store path or URL (required)")
    p.add_argument("--attribution", choices=("local", "thesis"), default="local",
                   help="how a failure is attributed to modules (docs/trials.md)")
    p.add_argument("--retry-as-failure", action="store_true", help="count a retry as a failed execution")
    p.add_argument("--by", nargs="+", choices=("operator", "condition", "trial_index", "level"), help="one file per group")
    p.add_argument("--where", action="append", metavar="KEY=VALUE", help="keep only events with this column value (repeatable; KEY one of the store's columns)")
    p.add_argument("--min-n", type=int, default=10, help="warn about modes with fewer executions (10)")
    p.add_argument("--credible", type=float, default=0.95, help="interval probability (0.95)")
    p.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples for cost intervals")
    p.add_argument("--seed", type=int, default=0, help="bootstrap random seed")
    p.add_argument("-o", "--output", required=True, help="OUT.yaml, or a directory with --by")
    p.add_argument("--json", action="store_true", help="print the result as JSON (default: a summary line)")
    _add_task_choice(p)
    p.set_defaults(handler=_warnings_to_stderr(_cmd_fit))

    p = sub.add_parser("compare", help="predicted vs measured cost per autonomy level (Tables 6.3/6.4)")
    p.add_argument("task", metavar="TASK", help="the task file whose predictions are compared")
    p.add_argument("--store", required=True, help="trial store path or URL (required)")
    p.add_argument("--where", action="append", metavar="KEY=VALUE", help="keep only events with this column value (repeatable; KEY one of the store's columns)")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.add_argument("--plot", metavar="FILE.png", help="write the cost curves")
    _add_task_choice(p)
    p.set_defaults(handler=_warnings_to_stderr(_cmd_compare))
