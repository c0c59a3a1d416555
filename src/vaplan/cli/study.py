"""``vaplan study``: a study with people from protocol to report (init, status, pilot, fit, report)."""

from __future__ import annotations

import os
import sys

__all__ = ["register"]

_CELLS = ("uncluttered", "cluttered", "disinfection", "sampled", "ros1")


def _levels(text: str) -> list[int]:
    import argparse

    from vaplan._checks import reject

    try:
        out = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        reject(text, "", "levels separated by commas (0,2,...)", error=argparse.ArgumentTypeError)
    if not out:
        reject(text, "", "at least one level (0,2,...)", error=argparse.ArgumentTypeError)
    return out


def _names(text: str) -> list[str]:
    import argparse

    from vaplan._checks import reject

    out = [x.strip() for x in text.split(",") if x.strip()]
    if not out:
        reject(text, "", "at least one condition (a,b,...)", error=argparse.ArgumentTypeError)
    return out


def register(subparsers) -> None:
    p = subparsers.add_parser("study", help="run the thesis' study with people: protocol, sessions, pilot, report")
    sub = p.add_subparsers(dest="study", metavar="STEP", required=True)
    i = sub.add_parser("init", help="write DIR/study.yaml (format vaplan-study/1) and copy the task into DIR")
    i.add_argument("dir", metavar="DIR", help="the study directory (created)")
    i.add_argument("--task", required=True, metavar="TASK",
                   help="the task file (or a bundled example's name, e.g. bin_picking_uncluttered)")
    i.add_argument("--cell", required=True, choices=_CELLS,
                   help="where the trials run: a simulated cell, sampled (the task's own numbers) or ros1")
    i.add_argument("--operators", required=True, type=int, metavar="N", help="operators op1..opN")
    i.add_argument("--training", type=int, default=1, metavar="K",
                   help="free training trials per operator, not fitted (default 1; 0: none)")
    i.add_argument("--rounds", type=int, default=3, metavar="R",
                   help="data rounds, each plan once per round (default 3, the thesis' three trials)")
    i.add_argument("--validation-trials", type=int, default=3, metavar="V",
                   help="validation trials per level and operator (default 3)")
    i.add_argument("--levels", type=_levels, default=None, metavar="0,2,...",
                   help="the validation levels (default every VAP+ level)")
    i.add_argument("--fit", choices=("pooled", "per_operator", "both"), default="pooled",
                   help="which fit prices the validation levels (default pooled)")
    i.add_argument("--conditions", type=_names, default=None, metavar="A,B",
                   help="several conditions (e.g. uncluttered,cluttered): every operator runs the phases under each, "
                        "the conditions' order counterbalanced (default one: the cell's)")
    i.add_argument("--seed", type=int, default=0, help="seed of the random orders and the pilot (default 0)")
    i.add_argument("--force", action="store_true", help="overwrite an existing study.yaml (never its trials)")
    i.set_defaults(handler=_init)
    s = sub.add_parser("status", help="progress per operator")
    s.add_argument("dir", metavar="DIR", help="the study directory")
    s.add_argument("--json", action="store_true", help="print {complete, operators: [{id, trials_done, "
                                                        "trials_planned}]} as JSON")
    s.set_defaults(handler=_status)
    pi = sub.add_parser("pilot", help="run the whole protocol with simulated operators (resumable)")
    pi.add_argument("dir", metavar="DIR", help="the study directory")
    pi.add_argument("--seed", type=int, default=None, help="seed of the simulated operators (default: the protocol's)")
    pi.add_argument("--limit", type=int, default=None, metavar="N", help="stop after N trials (default: all)")
    pi.add_argument("--quiet", action="store_true", help="no progress bar (drawn only on a terminal)")
    pi.set_defaults(handler=_pilot)
    f = sub.add_parser("fit", help="fit the data phase now and show the validation levels")
    f.add_argument("dir", metavar="DIR", help="the study directory")
    f.set_defaults(handler=_fit)
    r = sub.add_parser("report", help="write DIR/report.html, trials.csv, trials.parquet and trials.md")
    r.add_argument("dir", metavar="DIR", help="the study directory")
    r.set_defaults(handler=_report)


def _task_path(name: str) -> str:
    from importlib import resources

    from vaplan.errors import InputError

    if os.path.isfile(name):
        return name
    bundled = resources.files("vaplan") / "examples" / f"{name.removesuffix('.yaml')}.yaml"
    if bundled.is_file():
        return str(bundled)
    raise InputError("no such task file (nor a bundled example of that name)", source=name, place="--task")


def _init(args) -> int:
    import shutil

    from vaplan._checks import check_int
    from vaplan.cli._output import written
    from vaplan.cli._tasks import load_task_file
    from vaplan.errors import InputError
    from vaplan.study import make_protocol, write_protocol

    check_int(args.operators, "operators", low=1, place="--operators")
    check_int(args.training, "training", low=0, place="--training")
    check_int(args.rounds, "rounds", low=1, place="--rounds")
    check_int(args.validation_trials, "validation trials", low=1, place="--validation-trials")
    check_int(args.seed, "seed", low=0, place="--seed")
    src = _task_path(args.task)
    task = load_task_file(src)
    d = args.dir
    if os.path.exists(os.path.join(d, "study.yaml")) and not args.force:
        raise InputError("already has a study.yaml (--force overwrites the protocol, never the trials)", source=d)
    try:
        proto = make_protocol(task, "task.yaml", cell=args.cell, operators=args.operators, training=args.training,
                              rounds=args.rounds, validation_trials=args.validation_trials, levels=args.levels,
                              seed=args.seed, fit=args.fit, conditions=args.conditions)
    except InputError as exc:
        place = ("--levels" if exc.place and "levels" in exc.place else
                 "--conditions" if exc.place and "condition" in exc.place else exc.place)
        raise InputError(exc.message, place=place) from None
    try:
        os.makedirs(d, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the directory: {exc.strerror or exc}", source=d) from None
    if os.path.abspath(src) != os.path.abspath(os.path.join(d, "task.yaml")):
        shutil.copyfile(src, os.path.join(d, "task.yaml"))
    path = write_protocol(proto, d)
    written(path, "the protocol")
    n = sum(len(ss) for ss in _schedules(proto).values())
    conds = f"; conditions {', '.join(proto.conditions)}" if len(proto.conditions) > 1 else ""
    print(f"{len(proto.operators)} operators, {n // len(proto.operators)} trials each; "
          f"data plans {', '.join(proto.plans)}{conds}")
    return 0


def _schedules(proto):
    from vaplan.study.schedule import schedules

    return schedules(proto)


def _status(args) -> int:
    from vaplan.cli._output import print_json
    from vaplan.study import open_study

    with open_study(args.dir) as study:
        s = study.status()
        if args.json:
            print_json(s)
            return 0
        for o in s["operators"]:
            nxt = study.next_trial(o["id"]) if o["trials_done"] < o["trials_planned"] else None
            where = "done" if nxt is None else (
                f"next {nxt.slot.phase} {nxt.slot.plan} trial {nxt.slot.trial_index} ({nxt.slot.trial_id})"
                if nxt.slot is not None else (f"owes {', '.join(nxt.questionnaires)} for {nxt.block}"
                                              if nxt.questionnaires else f"waits: {nxt.waiting}"))
            print(f"{o['id']}: {o['trials_done']}/{o['trials_planned']} trials; {where}")
        print("complete" if s["complete"] else "in progress")
    return 0


def _pilot(args) -> int:
    from vaplan._checks import check_int
    from vaplan.sim.phases import print_progress
    from vaplan.study import open_study
    from vaplan.study.run import pilot

    check_int(args.seed, "seed", low=0, allow_none=True, place="--seed")
    check_int(args.limit, "limit", low=0, allow_none=True, place="--limit")
    with open_study(args.dir) as study:
        res = pilot(study, seed=args.seed, limit=args.limit,
                    progress=None if args.quiet or not sys.stderr.isatty() else print_progress)
        status = study.status()
    lengths = list(res["session_seconds"].values())
    print(f"pilot: {res['trials']} trials run, {res['skipped']} done before, {res['interrupted']} interrupted "
          f"attempt(s) found; {res['wall_seconds']:.1f} s")
    print(f"session length (sum of trial times): mean {sum(lengths) / len(lengths) / 60:.1f} min, "
          f"max {max(lengths) / 60:.1f} min per operator; {'complete' if status['complete'] else 'in progress'}")
    return 0


def _fit(args) -> int:
    from vaplan.study import open_study

    with open_study(args.dir) as study:
        doc = study.fit()
    sections = doc["conditions"].items() if "conditions" in doc else [(None, doc)]
    fits = []
    for cond, sec in sections:
        at = "" if cond is None else f"{cond} "
        fits += ([(f"{at}pooled", sec["pooled"])] if sec.get("pooled") else []) + \
            [(f"{at}{op}", f) for op, f in sorted((sec.get("operators") or {}).items())]
    if not fits:
        print("no fit yet: the data phase is not done")
        return 0
    for name, f in fits:
        print(f"{name}: optimal level {f['optimal_level']} (from {f['trials']} data trials)")
        for lv in f["levels"]:
            print(f"  level {lv['level']}: E = {lv['expected_cost']:.4g}; autonomous "
                  f"{', '.join(lv['autonomous']) or '-'}")
    return 0


def _report(args) -> int:
    from vaplan.cli._output import written
    from vaplan.study import open_study
    from vaplan.study.report import write_report

    with open_study(args.dir) as study:
        out = write_report(study)
    for name in out["written"]:
        written(os.path.join(args.dir, name))
    if out.get("pdf_engine") is None:
        print("report.pdf not written: no PDF engine (WeasyPrint, wkhtmltopdf, Chromium or Chrome; VAPLAN_PDF=none "
              "skips it)", file=sys.stderr)
    return 0
