"""A worked example of the robot side of vaplan's ROS executive: every module of a task served as an
actionlib action (``vaplan_msgs/ModuleAction``), here by a simulated robot.

Each (subtask, mode) of the task file - and each fixed step - becomes the action
``/vaplan/modules/<subtask or node>/<mode>``. The simulated module sends progress feedback, takes
``cost x --speed`` seconds of wall time, succeeds with the outcome probabilities of the file (a fault
otherwise) and reports the file's cost as its measured cost. A real robot replaces ``simulated``
with its own code (move the arm, wait for the detector, ...) and reports what it measured.

    export ROS_MASTER_URI=http://127.0.0.1:11311
    python examples/ros_module_server.py examples/pick_and_place_vap.yaml --speed 0.01
    vaplan ros executive examples/pick_and_place_vap.yaml --optimal --trials 5 --store trials.db
"""

from __future__ import annotations

import argparse
import random
import signal
import threading
import time

import vaplan
from vaplan.ros.modules import ModuleServer
from vaplan.ros.ros1 import init_node, shutdown
from vaplan.runtime import Fault, Success


def simulated(task, rng: random.Random, speed: float):
    """A module: sleep, report progress, draw the outcome of the goal's node and mode."""

    def module(goal, report):
        md = task.nodes[goal.node].modes[goal.mode]
        group = md.groups[0]
        steps = 5
        for i in range(steps):
            if report.cancelled:
                return Fault("cancelled")
            time.sleep(md.cost * speed / steps)
            report.progress((i + 1) / steps, f"{goal.subtask or goal.node}: step {i + 1}/{steps}")
        r = rng.random()
        for o in group.outcomes:
            if o.to in goal.successors:
                if r < o.p:
                    return Success(o.to, duration=md.cost)
                r -= o.p
        return Fault("simulated failure", duration=md.cost)

    return module


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task", help="a vaplan/1 task file")
    ap.add_argument("--speed", type=float, default=0.01, help="wall seconds per task second (default 0.01)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--namespace", default="/vaplan/modules")
    args = ap.parse_args(argv)
    task = vaplan.load_task(args.task)
    rng = random.Random(args.seed)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    init_node("vaplan_module_server", stop=stop)
    servers = []
    for nid, n in task.nodes.items():
        for mode in n.modes:
            key = n.subtask or nid
            name = f"{args.namespace}/{key}/{mode}"
            if all(s.name != name for s in servers):
                servers.append(ModuleServer(name, simulated(task, rng, args.speed)))
    print(f"serving {len(servers)} module actions under {args.namespace}", flush=True)
    stop.wait()
    shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
