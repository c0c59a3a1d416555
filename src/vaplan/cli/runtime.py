"""Runtime commands: ``simulate`` (Monte Carlo trials through the real executive)."""

from __future__ import annotations

import argparse
import sys

from vaplan._checks import check_level, reject
from vaplan.errors import InputError

__all__ = ["register"]


def _int_at_least(lo: int):
    word = "a positive integer" if lo == 1 else f"an integer >= {lo}"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = lo - 1
        if v < lo:
            reject(text, "", word, error=argparse.ArgumentTypeError)
        return v

    return parse


_positive = _int_at_least(1)
_nonneg = _int_at_least(0)


def policy_spec(args, task):
    """The policy of ``--level`` / ``--optimal`` / ``--vap`` / ``--plan`` (checked against ``task``)."""
    from vaplan.sim import PolicySpec

    if args.level is not None:
        k = len(task.switchable)  # levels 0..K, one per switchable subtask added
        spec = PolicySpec("level", check_level(args.level, k, source=args.file, place="--level"))
    elif args.optimal:
        spec = PolicySpec("optimal")
    elif args.vap is not None:
        from vaplan.planners import vap

        k = len(vap(task).ranking)  # NotAChainError names the file and the rule
        spec = PolicySpec("vap", check_level(args.vap, k, name="A_L", source=args.file, place="--vap"))
    else:
        names = [s.strip() for s in args.plan.split(",") if s.strip()]
        unknown = [s for s in names if s not in task.subtasks]
        if unknown:
            raise InputError(f"unknown subtask {unknown[0]!r} (declared: {', '.join(task.subtasks)})",
                             source=args.file, place="--plan")
        spec = PolicySpec("plan", tuple(names))
    return spec


def _simulate(args) -> int:
    from vaplan.cli._tasks import load_task_file as load_task
    from vaplan.planners import levels
    from vaplan.runtime import FailureHandling, open_recorder
    from vaplan.sim import simulate

    task = load_task(args.file)
    spec = policy_spec(args, task)
    failure = FailureHandling(on_fault=args.on_fault, max_attempts=args.max_attempts,
                              max_failures=args.max_failures)
    rec = open_recorder(args.store, durability="trial")
    try:
        show = not args.no_progress and sys.stderr.isatty()
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        with Progress(TextColumn("simulating"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                      console=Console(stderr=True), disable=not show, transient=True) as bar:
            job = bar.add_task("trials", total=args.trials)
            res = simulate(task, spec, trials=args.trials, operators=args.operators, seed=args.seed,
                           workers=args.workers, recorder=rec, failure=failure, duration=args.duration,
                           cv=args.cv, retry_p=args.retry_p, condition=args.condition,
                           progress=lambda n: bar.advance(job, n), scheduler=args.scheduler)
    finally:
        rec.close()
    from vaplan.cli._output import plural, written
    from vaplan.data.store import redact_url

    written(redact_url(args.store), f"{plural(res.trials, 'trial')} (run {res.run_id})")
    if args.json:
        from vaplan.cli._output import print_json

        print_json(res.to_dict())
        return 0
    unit = f" {task.units}" if task.units else ""
    lv = "" if res.level is None else f" level {res.level}"
    if spec.kind == "optimal":
        lv += f" (optimal of {len(levels(task).levels)} levels)"
    plan = ", ".join(res.plan) or "none"
    from vaplan.cli._output import printable

    print(printable(f"{task.name}: {res.policy}{lv}; autonomous: {plan}; seed {args.seed}"))
    capped = f", aborted at a cap {res.aborted}" if res.aborted else ""
    print(f"  trials {res.trials} (success {res.successes}, fault {res.faults}{capped}), "
          f"{plural(res.n_events, 'execution')} in {res.seconds:.2f} s")
    if res.measured is not None:
        print(f"  measured mean trial cost {res.mean_cost:.4g}{unit} +- {res.stderr:.2g} (standard error)")
    elif res.finishes:
        print(f"  measured mean trial cost unknown: {plural(res.aborted, 'trial')} did not finish within the caps "
              "(--max-failures)")
    else:
        print("  measured mean trial cost never finishes")
    print(f"  predicted E(start)       {f'{res.predicted:.4g}{unit}' if res.finishes else 'never finishes'}")
    if res.z is not None:
        print(f"  z = {res.z:+.2f}                a sampling statistic, (measured - predicted) / s.e.: "
              f"two-sided p = {res.z_p_value:.2g} under the model")
    print(f"  success probability      {res.success_probability:.4g} predicted, {res.measured_success:.4g} measured")
    return 0


def add_policy_args(p, *, required: bool = True) -> None:
    """``--level L | --optimal | --vap A_L | --plan P1,P2`` (one, required unless ``required`` is
    False); see :func:`policy_spec`."""
    pol = p.add_mutually_exclusive_group(required=required)
    pol.add_argument("--level", type=_nonneg, metavar="L", help="VAP+ autonomy level L (Alg. 3.1)")
    pol.add_argument("--optimal", action="store_true", help="the optimal VAP+ level")
    pol.add_argument("--vap", type=_nonneg, metavar="A_L", help="VAP threshold A_L (Alg. 2.1; sequential tasks)")
    pol.add_argument("--plan", "--autonomous", metavar="P1,P2",
                     help="a fixed plan: the autonomous subtasks, comma-separated")


def register(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="run simulated trials of a task through the executive and record them",
        description="Sample module outcomes and durations from TASK's parameters and run N trials "
        "through the real executive under one policy; every execution goes to the trial store.",
    )
    p.add_argument("file", metavar="TASK", help="a vaplan/1 task file (the simulated world)")
    add_policy_args(p)
    p.add_argument("--trials", type=_positive, required=True, metavar="N", help="number of trials")
    p.add_argument("--operators", type=_nonneg, default=0, metavar="M",
                   help="simulated operators with skill and learning (default 0: the file's numbers exactly)")
    p.add_argument("--store", required=True, metavar="S", help="trial store: a SQLite file or sqlite:///path")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--workers", type=_positive, default=None, help="worker processes (default: one per core, at most one per 500 trials: "
                        "up to 500 trials run in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the trial chunks on an existing Dask cluster (e.g. tcp://10.0.0.5:8786)")
    p.add_argument("--duration", choices=("gamma", "exponential", "lognormal", "fixed"), default="gamma",
                   help="duration distribution, mean = the file's cost (default gamma)")
    p.add_argument("--cv", type=float, default=0.3, help="coefficient of variation of durations (default 0.3)")
    p.add_argument("--retry-p", type=float, default=0.0, help="probability of a manual soft error (default 0)")
    p.add_argument("--on-fault", choices=("end", "reset", "operator"), default="end",
                   help="what a hard fault does (default end: the model's assumption)")
    p.add_argument("--max-attempts", type=_positive, default=3, help="cap for reset / operator hand-over")
    p.add_argument("--max-failures", type=_nonneg, default=100, metavar="N",
                   help="failure transitions (failure_to) per trial before it is aborted (default 100)")
    p.add_argument("--condition", default=None, help="condition label recorded with every event")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", "--no-progress", dest="no_progress", action="store_true",
                   help="no progress bar (it is drawn only on a terminal)")
    p.set_defaults(handler=_simulate)
