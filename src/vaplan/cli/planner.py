"""Planner commands: ``levels``, ``cost``, ``optimum``, ``vap``, ``check``, ``export``, ``convert``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import NoReturn

from vaplan._checks import check_level, check_number, reject
from vaplan.cli._output import add_wide, escape, plural, written
from vaplan.errors import InputError, PlanError, VaplanError

__all__ = ["register"]


# -- shared helpers --------------------------------------------------------------------------------
def _load(path: str):
    from vaplan.cli._tasks import load_task_file

    return load_task_file(path)


def _console(args):
    from vaplan.cli._output import console

    return console(wide=getattr(args, "wide", False))


def _print_json(obj) -> None:
    from vaplan.cli._output import print_json

    print_json(obj)


def _subtask_list(task, text: str | None, path: str, flag: str) -> list[str]:
    """Parse ``a,b,c``; unknown subtasks are an error naming the file and the flag."""
    if text is None:
        return []
    names = [s.strip() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in task.subtasks]
    if unknown:
        raise InputError(
            f"unknown subtask {unknown[0]!r} (declared: {', '.join(task.subtasks)})", source=path, place=flag
        )
    return names


def _in_context(task, args):
    """The task under ``--context NAME`` (the file's values without it)."""
    name = getattr(args, "context", None)
    if name is None:
        return task
    from vaplan.model import in_context

    try:
        return in_context(task, name)
    except PlanError as exc:
        raise InputError(str(exc), source=args.file, place="--context") from None


def _context_option(p) -> None:
    p.add_argument("--context", metavar="NAME",
                   help="plan under one of the file's contexts (its parameter changes; default: the file's values)")


def _given_plan(task, args) -> dict | None:
    """``--autonomous``/``--plan`` on levels and optimum: that plan's E and P beside the result."""
    if getattr(args, "autonomous", None) is None and getattr(args, "plan", None) is None:
        return None
    from vaplan.engine import expected_cost

    auto = _resolve_plan(task, args)
    res = (expected_cost(task, modes=auto, semantics=args.semantics) if isinstance(auto, dict)
           else expected_cost(task, auto, semantics=args.semantics))
    return {"autonomous": list(res.autonomous), "modes": dict(res.modes),
            "expected_cost": json_number(res.expected_cost), "success_probability": res.success_probability}


def _unit(task) -> str:
    return f" {escape(task.units)}" if task.units else ""


def json_number(x: float | None) -> float | None:
    """A number for JSON: ``None`` for None and non-finite values (never finishes)."""
    import math

    return None if x is None or not math.isfinite(x) else float(x)


def _fmt(x: float | None) -> str:
    """A cost for the tables: ``+inf`` (a plan that may never finish) is "never finishes"."""
    if x is None:
        return "-"
    if x == float("inf"):
        return "never finishes"
    return f"{x:.4g}" if abs(x) < 1e5 else f"{x:.6g}"


# -- levels ----------------------------------------------------------------------------------------
def _levels(args) -> int:
    from vaplan.planners import levels

    task = _in_context(_load(args.file), args)
    res = levels(task, semantics=args.semantics, with_optimum="auto")  # the global optimum beside the ladder, unless costly
    best = res.global_optimum
    given = _given_plan(task, args)
    if args.plot:
        from vaplan.plots import plot_levels

        plot_levels(res, best, args.plot)
        written(args.plot, "cost curve")
    if args.json:
        doc = res.to_dict()
        if given is not None:
            doc["plan"] = given
        _print_json(doc)
        return 0
    from rich import box
    from rich.table import Table

    from vaplan.cli._output import escape, print_table

    units = f" ({task.units})" if task.units else ""
    unit = f" {task.units}" if task.units else ""
    console = _console(args)
    cell = max(len(_fmt(level.expected_cost)) for level in res.levels)
    longest = max(len(f"{s} {task.subtasks[s]}".strip()) for s in task.subtasks)
    # on a terminal a long description is cut to fit (marked "…"); in a pipe or with --wide never
    name_w = None if console.soft_wrap else max(12, min(40, longest))
    rows = []
    from vaplan.model import choices

    letters = _mode_letters(task) if task.multimode else {}
    for s in task.subtasks:
        if letters and s in choices(task):
            cells = [letters[level.modes[s]] for level in res.levels]
        elif s in task.switchable:
            cells = ["A" if s in level.autonomous else "M" for level in res.levels]
        elif s in task.fixed_subtasks:
            kind = task.fixed_subtasks[s]
            cells = [{"autonomous": "a", "manual": "m"}.get(kind, "·")] * len(res.levels)
        else:
            cells = ["-"] * len(res.levels)
        rows.append((escape(f"{s} {task.subtasks[s]}".strip()), cells))

    def make_table(lo, hi):
        reading = " (thesis reading)" if res.semantics == "thesis" else ""
        t = Table(title=escape(f"{task.name}: VAP+ autonomy levels{reading}"), title_justify="left",
                  box=box.SIMPLE_HEAD, pad_edge=False)
        t.add_column("subtask", no_wrap=True, max_width=name_w, overflow="ellipsis")
        for level in res.levels[lo:hi]:
            style = "bold green" if level.level == res.optimal_level else None
            t.add_column(str(level.level), justify="center", header_style=style, min_width=cell, no_wrap=True)
        for name, cells in rows:
            t.add_row(name, *cells[lo:hi])
        t.add_row(escape(f"E(start){units}"), *[_fmt(level.expected_cost) for level in res.levels[lo:hi]], style="bold")
        t.add_row("P(goal)", *[f"{level.success_probability:.3g}" for level in res.levels[lo:hi]])
        return t

    print_table(console, make_table, len(res.levels))
    if best is not None:
        glob = f"global optimum E = {_fmt(best.expected_cost)} ({best.method}), greedy gap {_fmt(res.greedy_gap)}"
    else:
        glob = "global optimum not computed here (many repeated subtasks): run `vaplan optimum`"
    console.print(
        f"optimal level: [bold]{res.optimal_level}[/] (E = {_fmt(res.optimal.expected_cost)}{unit}); "
        f"curve {'convex' if res.convex else '[yellow]not convex[/]'}; {glob}"
    )
    if letters:
        console.print(escape("; ".join(f"{c}: {m} ({task.modes[m]:g})" for m, c in letters.items())
                         + " at that level; a/m: fixed subtasks."))
    else:
        console.print("A/M: autonomous/manual at that level; a/m: fixed (not switchable) subtasks.")
    if given is not None:
        console.print(f"the given plan: E = {_fmt(given['expected_cost'])}{unit}, P(goal) {given['success_probability']:.6g}")
    if name_w is not None and longest > name_w:
        console.print(f"subtask descriptions cut to {name_w} characters (…): --wide prints them in full")
    return 0


def _mode_letters(task) -> dict[str, str]:
    """A letter (or a few) per declared mode for the level table: its first letter in capitals,
    made unique with more of its name or a number."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for m in task.modes:
        for n in range(1, len(m) + 1):
            c = m[:n].upper()
            if c not in used:
                break
        else:
            c = f"{m[:1].upper()}{len(used)}"
        used.add(c)
        out[m] = c
    return out


# -- cost ------------------------------------------------------------------------------------------
def _modes(task, autonomous) -> dict[str, str]:
    """Node id -> the mode the plan runs there (``goal`` at goals, ``fixed`` at fixed steps)."""
    if task.multimode or isinstance(autonomous, dict):
        from vaplan.model import modes_for_plan

        got = modes_for_plan(task, autonomous)
        return {nid: got.get(nid, "goal") for nid in task.nodes}
    out = {}
    for nid, n in task.nodes.items():
        if n.is_goal:
            out[nid] = "goal"
        elif n.switchable:
            out[nid] = "autonomous" if n.subtask in autonomous else "manual"
        else:
            out[nid] = next(iter(n.modes))
    return out


def _cost(args) -> int:
    from vaplan.engine import expected_cost

    task = _load(args.file)
    task = _in_context(task, args)
    auto = _resolve_plan(task, args)
    if isinstance(auto, dict):
        res = expected_cost(task, modes=auto, semantics=args.semantics)
        auto = list(res.autonomous)
    else:
        res = expected_cost(task, auto, semantics=args.semantics)
    from vaplan.engine.thesis import thesis_failure_costs

    constants = thesis_failure_costs(task, auto) if args.semantics == "thesis" and not task.multimode else ()
    modes = _modes(task, res.modes if task.multimode else res.autonomous)
    if args.json:  # everything the table shows: the plan, the units, each node's subtask and mode
        doc = {**res.to_dict(), "autonomous": list(res.autonomous), "units": task.units,
               "node_modes": {nid: {"subtask": task.nodes[nid].subtask, "mode": m} for nid, m in modes.items()}}
        if args.semantics == "thesis":
            doc["failure_costs"] = [c.to_dict() for c in constants]
        _print_json(doc)
        return 0
    rows = [(nid, task.nodes[nid].subtask or "", modes[nid], _fmt(val)) for nid, val in res.nodes.items()]
    console = _console(args)
    from vaplan.cli._output import print_rows

    title = (f"modes {', '.join(f'{k}={v}' for k, v in res.modes.items())}" if task.multimode
             else f"autonomous = [{', '.join(res.autonomous)}]")
    print_rows(console, f"{task.name}: E(node) for {title}",
               ("node", "subtask", "mode", f"E{f' ({task.units})' if task.units else ''}"), rows, left=(0, 1, 2))
    unit = f" {task.units}" if task.units and res.finishes else ""
    if constants:
        where = {"given": "the file's failure_cost", "abort": "no failure cost: an abort",
                 "forward": "E({to}), ahead: the feedforward cost", "back": "E({to}), back: the cost to go from there"}
        print_rows(console, "failure costs C_F of the thesis reading (each failure ends the task)",
                   ("group", "P(fail)", "C_F", "from"),
                   [(c.path, f"{c.failure_probability:.4g}", _fmt(c.cost), where[c.rule].format(to=c.to))
                    for c in constants], left=(0, 3))
    console.print(f"expected cost E(start) = [bold]{_fmt(res.expected_cost)}[/]{unit}; "
                  f"success probability {res.success_probability:.6g}"
                  + ("; thesis reading" if args.semantics == "thesis" else ""))
    return 0


# -- optimum ---------------------------------------------------------------------------------------
def _optimum(args) -> int:
    from vaplan.planners import levels, optimum

    task = _in_context(_load(args.file), args)
    from vaplan.engine import thesis

    thesis.reading(task, args.semantics)  # a file with no thesis reading is refused as itself, not as --method
    try:
        best = optimum(task, method=args.method, semantics=args.semantics)
    except PlanError as exc:
        raise InputError(str(exc), source=args.file, place="--method") from None
    import dataclasses

    # the VAP+ optimal level beside it
    res = dataclasses.replace(levels(task, semantics=args.semantics), global_optimum=best)
    given = _given_plan(task, args)
    if args.json:
        doc = {**best.to_dict(), "units": task.units, "vap_optimal_level": res.optimal_level,
               "vap_optimal_cost": json_number(res.optimal.expected_cost), "greedy_gap": json_number(res.greedy_gap)}
        if given is not None:
            doc["plan"] = given
        _print_json(doc)
        return 0
    console = _console(args)
    from vaplan.cli._output import escape

    reading = " (thesis reading)" if args.semantics == "thesis" else ""
    console.print(f"[bold]{escape(task.name)}[/]: global optimum by {best.method}{reading}")
    console.print(escape(f"  autonomous: {', '.join(best.autonomous) or '(none)'}"))
    if task.multimode:
        console.print(escape(f"  modes: {', '.join(f'{k}={v}' for k, v in best.modes.items()) or '(no choice)'}"))
    console.print(f"  expected cost: [bold]{_fmt(best.expected_cost)}[/]{_unit(task)}")
    console.print(f"  success probability: {best.success_probability:.6g}")
    console.print(f"  VAP+ optimal level {res.optimal_level}: {_fmt(res.optimal.expected_cost)}{_unit(task)} "
                  f"(greedy gap {_fmt(res.greedy_gap)})")
    if given is not None:
        console.print(f"  the given plan: {_fmt(given['expected_cost'])}{_unit(task)}")
    return 0


# -- contexts --------------------------------------------------------------------------------------
def _contexts(args) -> int:
    from vaplan.planners import contexts

    task = _load(args.file)
    if not task.contexts:
        raise InputError("the task declares no contexts (a top-level contexts: mapping)", source=args.file,
                         place="contexts")
    if args.accuracy is not None:
        check_number(args.accuracy, "", low=0, high=1, source=args.file, place="--accuracy")
    res = contexts(task, accuracy=args.accuracy)
    if args.json:
        _print_json(res.to_dict())
        return 0
    from vaplan.cli._output import print_rows

    console = _console(args)
    unit = _unit(task)

    def plan(modes) -> str:
        return ", ".join(f"{k}={v}" for k, v in modes.items()) or "-"

    rows = [(c.name, f"{c.p:.4g}", plan(c.modes), _fmt(c.expected_cost)) for c in res.contexts]
    rows.append(("blind (one plan for all)", "1", plan(res.blind.modes), _fmt(res.blind.expected_cost)))
    print_rows(console, f"{task.name}: the optimal plan per context", ("context", "p", "plan", "E"), rows, left=(0, 2))
    console.print(f"context-aware (each context its own plan): E = {_fmt(res.aware_expected_cost)}{unit}", markup=False)
    console.print(f"value of scene analysis (blind - aware): {_fmt(res.value_of_scene_analysis)}{unit} per trial",
                  markup=False)
    if res.accuracy is not None:
        console.print(f"with a classifier right with probability {res.accuracy:g}: E = "
                      f"{_fmt(res.expected_cost_at_accuracy)}{unit}, value {_fmt(res.value_at_accuracy)}{unit} per trial",
                      markup=False)
    return 0


# -- vap -------------------------------------------------------------------------------------------
def _vap(args) -> int:
    from vaplan.planners import vap

    task = _load(args.file)
    res = vap(task, semantics=args.semantics)
    if args.json:
        _print_json(res.to_dict())
        return 0
    from vaplan.cli._output import escape, print_rows

    reading = "P(goal) thesis" if res.semantics == "thesis" else "P(goal) finish"
    rows = [(str(level.level), ", ".join(level.autonomous) or "-", f"{level.one_pass_probability:.4f}",
             f"{level.success_probability:.4f}", _fmt(level.total_cost), _fmt(level.expected_cost)) for level in res.levels]
    console = _console(args)
    print_rows(console, f"{task.name}: VAP levels (ranking: {', '.join(res.ranking)})",
               ("A_L", "autonomous", "P(goal) (2.6)", reading, "total cost (2.7)", "E(start)"), rows, left=(1,))
    console.print("P(goal) (2.6): one pass through the subtasks succeeds (the product of the modules' p); "
                  f"{reading}: P(reach the goal) in the {res.semantics} reading.", markup=False)
    if res.mislabel:
        pairs = ", ".join(f"{a} > {b}: {'n/a' if p is None else f'{p:.3g}'}"
                          for a, b, p in zip(res.ranking, res.ranking[1:], res.mislabel, strict=False))
        console.print(escape(f"P(adjacent pair ranked wrong) (2.4): {pairs}"))
    return 0


# -- check -----------------------------------------------------------------------------------------
def _check(args) -> int:
    import warnings

    from vaplan.errors import VaplanWarning
    from vaplan.model import lint, load_task, refuse_never_ending_loops, trapping_loops

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", VaplanWarning)
        task = load_task(args.file)
    findings = lint(task)
    refuse_never_ending_loops(task, source=args.file)
    findings.extend(f"loops: {trap.describe()}" for trap in trapping_loops(task))
    # counted from the arrays when the fast readers built the task (walking its nodes would build them all)
    n_out = task.cached("n_outcomes", lambda: sum(len(g.outcomes) for n in task.nodes.values()
                                                  for m in n.modes.values() for g in m.groups))
    view = task.two_mode  # the nodes as --autonomous switches them (a task with modes of its own)
    rep = list(view.cached("repeated", lambda: tuple(
        s for s in task.switchable if sum(view.nodes[n].switchable for n in task.nodes_of[s]) > 1)))
    summary = {
        "file": args.file,
        "task": task.name,
        "units": task.units,
        "nodes": len(task.nodes),
        "start": task.start,
        "goals": list(task.goals),
        "outcomes": n_out,
        "subtasks": len(task.subtasks),
        "switchable": list(task.switchable),
        "fixed": dict(task.fixed_subtasks),
        "repeated": rep,
        "cyclic": bool(task.cyclic),
        "warnings": findings,
    }
    if args.json:
        _print_json(summary)
        return 0
    console = _console(args)
    from vaplan.cli._output import escape

    console.print(f"[green]ok[/] {escape(f'{args.file}: {task.name}')}")
    console.print(f"  {plural(len(task.nodes), 'node')} ({plural(len(task.goals), 'goal')}), {plural(n_out, 'outcome')}, "
                  f"start {task.start}", markup=False)
    console.print(f"  {plural(len(task.subtasks), 'subtask')}; K = {len(task.switchable)} switchable: "
                  f"{', '.join(task.switchable) or '-'}", markup=False)
    if task.fixed_subtasks:
        console.print("  fixed: " + ", ".join(f"{s} ({k})" for s, k in task.fixed_subtasks.items()), markup=False)
    if rep:
        console.print(f"  repeated at several switchable nodes: {', '.join(rep)} (optimum: branch_and_bound)", markup=False)
    for w in findings:
        console.print(f"  [yellow]warning[/]: {escape(str(w))}")
    return 0


# -- export ----------------------------------------------------------------------------------------
def _plan_options(p) -> None:
    """The plan choice every command shares: ``--autonomous``, ``--plan``, ``--level``, ``--optimal``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--autonomous", metavar="A,B,...",
                   help="subtasks run autonomously, the others manually (default: all manual)")
    g.add_argument("--plan", help="subtask=mode,... | a,b,... | optimum | optimal-level | level:N | plan.json")
    g.add_argument("--level", type=int, metavar="L", help="the plan of VAP+ ladder level L (Alg. 3.1)")
    g.add_argument("--optimal", action="store_true", help="the plan of the optimal VAP+ level")


def _modes_plan(task, spec: str, path: str) -> dict[str, str]:
    """``--plan subtask=mode,...``: a modes plan; an unknown subtask or undeclared mode is an error
    naming the file, the flag and the nearest name."""
    from vaplan.model import check_modes_plan

    plan: dict[str, str] = {}
    for item in (x.strip() for x in spec.split(",")):
        if not item:
            continue
        s, sep, m = (x.strip() for x in item.partition("="))
        if not sep or not s or not m:
            raise InputError(f"{item!r}: give subtask=mode pairs, e.g. P1=assisted,P2=autonomous",
                             source=path, place="--plan")
        if s in plan:
            raise InputError(f"subtask {s!r} given twice", source=path, place="--plan")
        plan[s] = m
    try:
        return check_modes_plan(task, plan, where=spec)
    except PlanError as exc:
        raise InputError(str(exc).split(": ", 1)[1], source=path, place="--plan") from None


def _given_plan_options(p) -> None:
    """``--autonomous``/``--plan`` on levels and optimum: a plan evaluated beside the result."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--autonomous", metavar="A,B,...", help="also evaluate this plan (subtasks run autonomously)")
    g.add_argument("--plan", metavar="S=MODE,...", help="also evaluate this plan (subtask=mode pairs, or as cost's)")


def _bad_plan_file(spec: str, shown: str) -> NoReturn:
    reject(spec, "a plan file", "JSON with an 'autonomous' list of subtask ids", shown=shown, source=spec)


def _resolve_plan(task, args) -> list[str] | dict[str, str]:
    """``--autonomous a,b``, ``--level L``, ``--optimal`` or ``--plan`` (a comma list, ``optimum``,
    ``optimal-level``, ``level:N``, ``subtask=mode,...`` (a modes plan), or a JSON file with an
    ``autonomous`` list or a ``modes`` mapping, such as ``vaplan optimum --json`` writes). A modes plan
    comes back as a dict, every other plan as the autonomous subtasks."""
    flag = "--plan"
    if getattr(args, "level", None) is not None:
        args.plan, flag = f"level:{args.level}", "--level"
    elif getattr(args, "optimal", False):
        args.plan = "optimal-level"
    if args.autonomous is not None and args.plan is not None:
        raise InputError("give --autonomous or --plan, not both", source=args.file, place="--plan")
    if args.plan is None:
        return _subtask_list(task, args.autonomous, args.file, "--autonomous")
    spec = args.plan.strip()
    if "=" in spec:
        return _modes_plan(task, spec, args.file)
    from vaplan.planners import levels, optimum

    semantics = getattr(args, "semantics", "finish")
    multi = task.multimode
    if spec == "optimum":
        best = optimum(task, semantics=semantics)
        return dict(best.modes) if multi else list(best.autonomous)
    if spec == "optimal-level":
        opt = levels(task, semantics=semantics).optimal
        return dict(opt.modes) if multi else list(opt.autonomous)
    if spec.startswith("level:"):
        res = levels(task, semantics=semantics)
        try:
            value: object = int(spec[6:])
        except ValueError:
            value = spec[6:]
        level = res.levels[check_level(value, len(res.levels) - 1, source=args.file, place=flag)]
        return dict(level.modes) if multi else list(level.autonomous)
    if os.path.isfile(spec):
        try:
            with open(spec, encoding="utf-8") as fh:
                data = json.load(fh)
        except OSError as exc:
            _bad_plan_file(spec, f"a file that cannot be read ({exc.strerror or exc})")
        except ValueError:  # not JSON, or not UTF-8
            _bad_plan_file(spec, "text that is not JSON")
        if multi and isinstance(data, dict) and isinstance(data.get("modes"), dict):
            pairs = ",".join(f"{k}={v}" for k, v in data["modes"].items())
            return _modes_plan(task, pairs, spec) if pairs else {}
        names = data.get("autonomous") if isinstance(data, dict) else None
        if not isinstance(names, list) or not all(isinstance(s, str) for s in names):
            _bad_plan_file(spec, "JSON without an 'autonomous' list of strings")
        return _subtask_list(task, ",".join(names), spec, "autonomous")
    return _subtask_list(task, spec, args.file, "--plan")


def plan_for_export(task, plan):
    """``(task, autonomous)`` an export or drawing shows for ``plan``: on a task with modes of its
    own, the task whose nodes offer only the mode the plan runs there (under its name) with no
    autonomous subtasks; a ``subtask=mode`` plan on a two-mode file as its autonomous subtasks."""
    if task.multimode:
        from vaplan.model import fixed_view, modes_of_autonomous

        modes = plan if isinstance(plan, dict) else modes_of_autonomous(task, plan)
        return fixed_view(task, modes, keep_names=True), []
    if isinstance(plan, dict):
        return task, [s for s, m in plan.items() if m == "autonomous"]
    return task, plan


def export_modes(task, plan) -> dict | None:
    """The modes plan a drawing or a behavior tree of a task with modes of its own runs (``None`` on
    a two-mode task: ``plan_for_export``'s autonomous subtasks)."""
    if not task.multimode:
        return None
    from vaplan.model import modes_of_autonomous

    return dict(plan) if isinstance(plan, dict) else modes_of_autonomous(task, plan)


def _export(args) -> int:
    from vaplan.engine.thesis import reading

    task = _load(args.file)
    plan = _resolve_plan(task, args)
    modes = export_modes(task, plan)  # a drawing and a tree show every mode a node offers
    task, auto = (task, []) if modes is not None and args.to != "prism" else plan_for_export(task, plan)
    task = reading(task, args.semantics)  # the thesis reading exports the task whose failures end there
    if args.to == "prism":
        from vaplan.export import to_prism

        text = to_prism(task, auto, groups=args.groups or "all")
    elif args.groups is not None:
        runs = "a drawing shows" if args.to == "dot" else "a behavior tree runs"
        raise InputError(f"--groups applies to --to prism ({runs} the followed groups)", place="--groups")
    elif args.to == "dot":
        from vaplan.export.graph import to_dot

        text = to_dot(task, auto, modes=modes)
    else:
        try:
            from vaplan.export.behaviortree import to_behaviortree_xml
        except ImportError as exc:  # pragma: no cover - the runtime package ships with vaplan
            raise VaplanError(f"behaviortree export is unavailable: {exc}") from None
        text = to_behaviortree_xml(task, autonomous=auto, modes=modes)
    if args.output:
        from vaplan._files import atomic_write

        atomic_write(args.output, text)
        written(args.output, "PRISM model" if args.to == "prism" else "behavior tree")
    else:
        sys.stdout.write(text)
    return 0


# -- convert ---------------------------------------------------------------------------------------
def _convert(args) -> int:
    from vaplan.cli._output import plural, written
    from vaplan.model import write_task

    task = _load(args.file)
    write_task(task, args.output)
    written(args.output, f"task of {plural(len(task.nodes), 'node')}")
    return 0


# -- registration ----------------------------------------------------------------------------------
def _semantics_option(p) -> None:
    """``--semantics thesis|finish``: the reading of the task file (docs/planners.md)."""
    p.add_argument("--semantics", choices=("finish", "thesis"), default="finish",
                   help="finish: a failure with failure_to continues there, E is the expected cost to finish; "
                        "thesis: every failure ends the task at a constant cost, Eq. 3.11-3.15 as printed "
                        "(default: finish)")


def _warm_up(args) -> int:
    from vaplan.cli._warmup import warm_up

    report = (lambda line: print(line, file=sys.stderr)) if args.verbose else None
    res = warm_up(report)
    if args.json:
        _print_json(res)
    else:
        print(f"kernels ready: {plural(res['signatures'], 'compiled signature')} from {plural(res['tasks'], 'task')} "
              f"in {res['seconds']:.1f} s")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    def add(name: str, help: str, handler):
        p = sub.add_parser(name, help=help, description=help)
        p.add_argument("file", metavar="FILE", help="task file (vaplan/1: YAML, .json or .vaplan.npz)")
        p.set_defaults(handler=handler)
        return p

    p = add("levels", "VAP+ ladder of autonomy levels (Alg. 3.1) and the optimal level", _levels)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", metavar="PNG", help="write the cost curve over the levels")
    _semantics_option(p)
    _context_option(p)
    _given_plan_options(p)
    add_wide(p)

    p = add("cost", "expected cost E(start) of one plan (Eq. 3.8-3.15), and E at every node", _cost)
    _plan_options(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    _semantics_option(p)
    _context_option(p)
    add_wide(p)

    p = add("optimum", "exact global optimum over all plans (2^K, or the product of the modes)", _optimum)
    p.add_argument("--method", default="auto", help="auto | bellman | branch_and_bound | exhaustive")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    _semantics_option(p)
    _context_option(p)
    _given_plan_options(p)

    p = add("contexts", "the optimal plan per context, the best single plan, and the value of scene analysis",
            _contexts)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--accuracy", type=float, metavar="A",
                   help="also the value with a scene classifier right with probability A")
    add_wide(p)

    p = add("vap", "VAP levels of a sequential task (Ch. 2, Eq. 2.3-2.7)", _vap)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    _semantics_option(p)
    add_wide(p)

    p = add("check", "validate a task file and summarise it", _check)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")

    p = add("export", "export a plan's model (PRISM DTMC/MDP, BehaviorTree.CPP XML, or a Graphviz DOT drawing)",
            _export)
    p.add_argument("--to", required=True, choices=("prism", "behaviortree", "dot"), help="target format")
    p.add_argument("--groups", choices=("all", "followed"), default=None,
                   help="prism: every group a choice (an MDP; default) or only the group each mode "
                        "follows (a DTMC whose P=? [ F \"goal\" ] is the success probability)")
    _plan_options(p)
    p.add_argument("-o", "--output", metavar="FILE", help="write here instead of stdout")
    _semantics_option(p)

    p = add("convert", "write a task file in another format (.json, .yaml, or the binary .vaplan.npz)", _convert)
    p.add_argument("output", metavar="OUTPUT", help="the new file; its name ending chooses the format")

    help = ("compile every kernel the commands use into Numba's cache (once after installing; "
            "make install runs it)")
    p = sub.add_parser("warm-up", help=help, description=help)
    p.set_defaults(handler=_warm_up)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("-v", "--verbose", action="store_true", help="one line per warm-up task on stderr")

