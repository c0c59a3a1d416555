"""``vaplan draw``: a picture of the task graph under a plan (SVG, or Graphviz DOT)."""

from __future__ import annotations

import argparse
import os
import sys

from vaplan.errors import InputError

__all__ = ["register"]

#: What ``-o`` may name: an SVG drawing, or the DOT text it is drawn from.
DRAW_EXTS = (".svg", ".dot", ".gv")


def _draw(args) -> int:
    from vaplan._files import atomic_write, check_output
    from vaplan.cli.planner import _load, _resolve_plan, export_modes, plan_for_export
    from vaplan.errors import PlanError
    from vaplan.export.graph import to_dot, to_svg

    if args.output:
        check_output(args.output, exts=DRAW_EXTS, place="--output")
    task = _load(args.file)
    plan = _resolve_plan(task, args)
    modes = export_modes(task, plan)  # every mode a node offers is drawn
    task, auto = (task, []) if modes is not None else plan_for_export(task, plan)
    dot = bool(args.output) and os.path.splitext(args.output)[1].lower() in (".dot", ".gv")
    try:
        text = to_dot(task, auto, modes=modes) if dot else to_svg(task, auto, layout=args.layout, modes=modes)
    except PlanError as exc:
        raise InputError(str(exc), source=args.file, place="--layout") from None
    if not args.output:
        sys.stdout.write(text)
        return 0
    atomic_write(args.output, text)
    print(f"written to {args.output}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from vaplan.cli.planner import _plan_options

    help = "draw the task graph under a plan: nodes coloured by mode, edges labelled with p (SVG or DOT)"
    p = sub.add_parser("draw", help=help, description=help + ". Graphviz's dot lays it out when installed, "
                       "else a built-in layered layout.")
    p.add_argument("file", metavar="TASK", help="task file (vaplan/1, YAML or .json)")
    _plan_options(p)
    p.add_argument("--layout", choices=("auto", "dot", "builtin"), default="auto",
                   help="auto: Graphviz dot if on the PATH, else built-in")
    p.add_argument("-o", "--output", metavar="FILE", help="task.svg, or task.dot for the DOT text (default: SVG on stdout)")
    p.set_defaults(handler=_draw)
