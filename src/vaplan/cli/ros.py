"""``vaplan ros``: vaplan's executive as a ROS 1 node, and the environment ROS tools need.

* ``vaplan ros executive TASK (--level L | --optimal | --vap A_L | --plan P1,P2) [--trials N]
  [--store S]`` runs trials whose modules are actionlib actions ``/vaplan/modules/<subtask>/<mode>``,
  publishing ``/vaplan/state`` and ``/vaplan/events`` and taking operator input on ``/vaplan/...``
  topics (``docs/ros.md``); prints one JSON line per trial.
* ``vaplan ros executive TASK --requests --store S`` instead runs the trials it is sent on
  ``/vaplan/trial`` (the plan, the trial's id, operator, condition, phase and index; the Study page of
  ``vaplan serve --study`` sends them) until SIGINT / SIGTERM.
* ``vaplan ros env`` prints ``export ROS_PACKAGE_PATH=...`` so ``rostopic echo`` and ``rosbag``
  decode ``rosfuse_msgs`` and ``vaplan_msgs``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import threading

from vaplan.cli.runtime import _positive, add_policy_args, policy_spec


def register(subparsers) -> None:
    p = subparsers.add_parser("ros", help="the executive as a ROS 1 node; ROS environment")
    sub = p.add_subparsers(dest="ros_command", metavar="ACTION")
    sub.required = True

    executive_parser = sub.add_parser("executive", help="run trials with actionlib modules, state and events on ROS 1")
    executive_parser.add_argument("file", metavar="TASK", help="a vaplan/1 task file")
    add_policy_args(executive_parser, required=False)
    executive_parser.add_argument("--requests", action="store_true",
                                  help="instead of a policy: run the trial requests sent on <namespace>/trial (the "
                                       "Study page's), until stopped")
    executive_parser.add_argument("--trials", type=_positive, default=None, metavar="N",
                                  help="trials to run (default 1; with --requests: no limit)")
    executive_parser.add_argument("--store", metavar="S", help="trial store to record into (SQLite path or URL)")
    executive_parser.add_argument("--namespace", default="/vaplan", help="topics' namespace (default /vaplan)")
    executive_parser.add_argument("--modules", default="/vaplan/modules", metavar="NS",
                                  help="namespace of the module actions (default /vaplan/modules)")
    executive_parser.add_argument("--manual", choices=("action", "operator"), default="action",
                                  help="manual modes: actions like the others (default), or answered by the operator "
                                       "on <namespace>/answer")
    executive_parser.add_argument("--server-timeout", type=float, default=10.0, metavar="S",
                                  help="how long a module waits for its action server (default 10 s)")
    executive_parser.add_argument("--operator-id", default=None, help="operator recorded with every event")
    executive_parser.add_argument("--condition", default=None, help="condition label recorded with every event")
    executive_parser.add_argument("--on-fault", choices=("end", "reset", "operator"), default="end",
                                  help="what a hard fault without a failure transition does (default end)")
    executive_parser.add_argument("--node", default="vaplan_executive", help="ROS node name")
    executive_parser.add_argument("--wait-subscribers", type=float, default=1.0, metavar="S",
                                  help="wait up to S seconds for a subscriber of the state or events (default 1)")
    executive_parser.add_argument("--linger", type=float, default=0.5, metavar="S",
                                  help="keep the node up this long after the last trial (latched state; default 0.5 s)")
    executive_parser.set_defaults(handler=_executive)

    v = sub.add_parser("env", help="print export lines so rostopic/rosbag decode vaplan's messages")
    v.set_defaults(handler=_env)


def _executive(args: argparse.Namespace) -> int:
    import time

    from vaplan.cli._tasks import load_task_file as load_task
    from vaplan.errors import InputError
    from vaplan.ros.executive_node import ActionModules, RosExecutive, RosOperator
    from vaplan.ros.ros1 import init_node, shutdown
    from vaplan.runtime import Executive, FailureHandling, FixedPlan, open_recorder
    from vaplan.sim.runner import make_policy

    given = args.level is not None or args.optimal or args.vap is not None or args.plan is not None
    if given == args.requests:
        raise InputError("give one of --level, --optimal, --vap, --plan or --requests", place="ros executive")
    task = load_task(args.file)
    policy = FixedPlan(()) if args.requests else make_policy(policy_spec(args, task))
    stop = threading.Event()
    op = RosOperator()
    rec = open_recorder(args.store) if args.store else None
    ex = Executive(task, policy, modules=ActionModules(task, namespace=args.modules,
                                                       server_timeout=args.server_timeout, manual=args.manual),
                   operator=op, recorder=rec, failure=FailureHandling(on_fault=args.on_fault))

    def on_signal(signum, frame) -> None:
        stop.set()
        ex.stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if not init_node(args.node, stop=stop):
            return 0
        node = RosExecutive(ex, namespace=args.namespace, requests=args.requests)
        node.wait_for_subscribers(args.wait_subscribers)
        if args.requests:
            print("serving trial requests", flush=True)
            node.serve(stop, limit=args.trials,
                       on_result=lambda req, r: print(json.dumps({"request": req, **r.to_dict()}), flush=True))
        for i in range(0 if args.requests else args.trials or 1):
            if stop.is_set():
                break
            r = node.run_trial(operator_id=args.operator_id, condition=args.condition, trial_index=i + 1)
            print(json.dumps(r.to_dict()), flush=True)
        time.sleep(args.linger)
        node.close()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        ex.close()
        if rec is not None:
            rec.close()
        shutdown()
    return 0


def _env(args: argparse.Namespace) -> int:
    from vaplan.ros.msgs import ros1_env

    for k, v in ros1_env().items():
        print(f"export {k}={shlex.quote(v)}")
    return 0
