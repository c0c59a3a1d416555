"""Console command: ``vaplan serve`` (the operator and planning console in the browser)."""

from __future__ import annotations

import argparse
import os

from vaplan._checks import check_int, reject
from vaplan.errors import InputError

__all__ = ["register", "app_options"]


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= 65535:
        reject(text, "", "a port number in [0, 65535]", error=argparse.ArgumentTypeError)
    return v


def app_options(args) -> dict:
    """Check ``vaplan serve``'s arguments and return the keyword options of
    :func:`vaplan.web.create_app` (also :func:`vaplan.web.serve`) they stand for."""
    from vaplan.web.security import check_bind, check_token

    # VAPLAN_TOKEN set but empty is a mistake, as --token '' is: refused, never taken for "no token"
    token = args.token if args.token is not None else os.environ.get("VAPLAN_TOKEN")
    try:
        check_token(token)
    except InputError as exc:
        raise InputError(exc.message, place="--token" if args.token is not None else "VAPLAN_TOKEN") from None
    check_bind(args.host, token)  # before anything is loaded: refuse early, one line
    for f in args.task or ():
        if not os.path.isfile(f):
            raise InputError("no such task file", source=f)
    check_int(args.max_upload, "max_upload (bytes)", low=1, place="--max-upload")
    if args.cell and args.demo:
        raise InputError("--cell and --demo are exclusive (both attach an executive)", place="--cell")
    opts = {"token": token, "tasks": args.task or (), "store": args.store, "demo": args.demo,
            "max_upload": args.max_upload, "speed": args.demo_speed}
    if args.cell:
        opts.update(cell=args.cell, cell_seed=args.cell_seed)
    if getattr(args, "ros1", False):
        opts["ros1"] = True
    if getattr(args, "study", None):
        if not os.path.isfile(os.path.join(args.study, "study.yaml")):
            raise InputError("no study.yaml (create one with vaplan study init)", source=args.study, place="--study")
        if args.cell:
            raise InputError("--study runs the protocol's cell; leave --cell out", place="--study")
        opts["study"] = args.study
    return opts


def _serve(args) -> int:
    from vaplan.web import serve

    opts = app_options(args)
    serve(host=args.host, port=args.port, **opts)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "serve", help="operator and planning console in the browser",
        description="Serve the vaplan console (Plan, Run, Data pages) over HTTP + WebSocket. Binds 127.0.0.1 "
                    "by default; a non-loopback --host needs --token, which every HTTP call must then send as "
                    "'Authorization: Bearer T' (or 'X-Vaplan-Token: T') and every WebSocket in its "
                    "Sec-WebSocket-Protocol header (docs/console.md).")
    p.add_argument("--task", action="append", metavar="FILE", help="open a task file (repeatable)")
    p.add_argument("--store", metavar="S", help="trial store path or URL (the Run page records into it)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    p.add_argument("--port", type=_port, default=8000, help="port (default 8000)")
    p.add_argument("--token", metavar="T", help="require this token on every call (env VAPLAN_TOKEN)")
    p.add_argument("--demo", action="store_true",
                   help="simulated executive and the bundled examples (and a demo trial store)")
    from vaplan.sim.cells import CELLS  # the registry imports no cell and no web stack

    p.add_argument("--cell", choices=tuple(CELLS), default=None,
                   help="a simulated MuJoCo cell: uncluttered | cluttered, the picking cell (thesis Ch. 6, the "
                        "bin-picking task), or disinfection, the door cell (Ch. 5, the disinfection task); the Run "
                        "page executes the task on it; manual modules are done by you in the teleop widget + HUD "
                        "(served under /cell/, same token rules), shown on the Run page while one is up")
    p.add_argument("--ros1", action="store_true",
                   help="show and drive a running ROS 1 executive (vaplan ros executive; ROS_MASTER_URI) "
                        "under /ros/")
    p.add_argument("--study", metavar="DIR", default=None,
                   help="a study directory (vaplan study init): the Study page under /study/ signs operators in "
                        "and runs the protocol's trials (docs/study.md)")
    p.add_argument("--cell-seed", type=int, default=0, metavar="N", help="layout seed of the cell (default 0)")
    p.add_argument("--max-upload", type=int, default=2 * 1024 * 1024, metavar="BYTES",
                   help="largest task upload (default 2 MiB)")
    p.add_argument("--demo-speed", type=float, default=None, metavar="SECONDS",
                   help="wall seconds per simulated second of module time (demo default 0.15, cell 0.5)")
    p.set_defaults(handler=_serve)
