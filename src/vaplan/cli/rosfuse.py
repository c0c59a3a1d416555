"""``vaplan rosfuse``: the ROSFuse serial bridge from the command line (thesis 4.1.12).

* ``vaplan rosfuse echo CONFIG [--port DEVICE]`` prints one JSON line per peripheral packet,
  ``{"name", "stamp", "fields"}`` with each member named and its unit from the configuration
  (``--layout``: the Fig. 4.12 message instead), and on SIGINT (or SIGTERM, or after ``--count``
  packets) a last line ``{"packets": N, "malformed": M}``.
* ``vaplan rosfuse send CONFIG --control NAME VALUES...`` writes one control packet and prints the
  message sent as one JSON line of the same shape.
* ``vaplan rosfuse bridge CONFIG [--port DEVICE] --bus ros1|ros2`` runs the bridge as a ROS node
  (``/rosfuse/peripheral/<name>``, ``/rosfuse/control/<name>``) until SIGINT or SIGTERM, then prints
  the ``echo`` summary line.
* ``vaplan rosfuse fake-device CONFIG [--link PATH]`` plays the configuration's device on a
  pseudo-terminal: a first line with the path to open (the link, else the pty), one JSON line per
  control received, and on SIGINT (or SIGTERM, or after ``--count`` rounds) a JSON line of counters.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from typing import TYPE_CHECKING

from vaplan._checks import check_int
from vaplan.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from vaplan.ros.ros1 import Ros1Bus
    from vaplan.ros.ros2 import Ros2Bus


def register(subparsers) -> None:
    p = subparsers.add_parser("rosfuse", help="ROSFuse microcontroller bridge: echo peripherals, send controls")
    sub = p.add_subparsers(dest="rosfuse_command", metavar="ACTION")
    sub.required = True

    e = sub.add_parser("echo", help="print peripheral packets as JSON lines")
    e.add_argument("config", metavar="CONFIG", help="configuration file (thesis Fig. 4.13)")
    e.add_argument("--port", metavar="DEVICE", help="serial device, overriding the file's <COM>")
    e.add_argument("--count", type=int, metavar="N", help="stop after N valid packets")
    e.add_argument("--wait", type=float, metavar="SECONDS", default=0.0,
                   help="keep trying to open the device this long (default: fail at once)")
    e.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="also publish on Zenoh, listening on ENDPOINT (e.g. tcp/127.0.0.1:7447)")
    e.add_argument("--layout", action="store_true",
                   help="print the Fig. 4.12 message (the arrays the ROS topics carry) instead of named fields")
    e.set_defaults(handler=_echo)

    s = sub.add_parser("send", help="write one control packet")
    s.add_argument("config", metavar="CONFIG", help="configuration file (thesis Fig. 4.13)")
    s.add_argument("--control", nargs="+", required=True, metavar=("NAME", "VALUES"),
                   help="control name then its values in packet order")
    s.add_argument("--port", metavar="DEVICE", help="serial device, overriding the file's <COM>")
    s.set_defaults(handler=_send)

    b = sub.add_parser("bridge", help="run the bridge as a ROS 1 node or on ROS 2's DDS topics")
    b.add_argument("config", metavar="CONFIG", help="configuration file (thesis Fig. 4.13)")
    b.add_argument("--port", metavar="DEVICE", help="serial device, overriding the file's <COM>")
    b.add_argument("--bus", choices=("ros1", "ros2"), default="ros1",
                   help="ros1: rospy and ROS_MASTER_URI (default); ros2: DDS topics rt/rosfuse/...")
    b.add_argument("--wait", type=float, metavar="SECONDS", default=0.0,
                   help="keep trying to open the device this long (default: fail at once)")
    b.add_argument("--node", default="rosfuse_bridge", metavar="NAME", help="ROS 1 node name")
    b.add_argument("--domain", type=int, default=None, metavar="ID",
                   help="ROS 2 / DDS domain (default ROS_DOMAIN_ID or 0)")
    b.add_argument("--cyclone-config", metavar="FILE|XML",
                   help="Cyclone DDS configuration (default CYCLONEDDS_URI, else loopback only)")
    b.set_defaults(handler=_bridge)

    f = sub.add_parser("fake-device", help="play the configuration's device on a pseudo-terminal (no hardware)")
    f.add_argument("config", metavar="CONFIG", help="configuration file (thesis Fig. 4.13)")
    f.add_argument("--rate", type=float, default=10.0, metavar="HZ",
                   help="rounds per second, each sending every peripheral once (default 10)")
    f.add_argument("--count", type=int, metavar="N", help="stop after N rounds (default: run until SIGINT)")
    f.add_argument("--link", metavar="PATH",
                   help="also make PATH a symlink to the pty, e.g. the configuration's <COM> (removed at exit)")
    f.set_defaults(handler=_fake_device)


def _open(bridge, args, *, wait_s: float = 0.0) -> None:
    from vaplan.rosfuse.bridge import LinkError

    try:
        bridge.wait_open(wait_s) if wait_s > 0 else bridge.open()
    except LinkError as exc:
        raise InputError(str(exc), source=args.config, place="--port" if args.port else "<COM>") from None


def _echo(args: argparse.Namespace) -> int:
    from vaplan.rosfuse.bridge import Bridge
    from vaplan.rosfuse.config import load_config

    cfg = load_config(args.config)
    if args.count is not None:
        check_int(args.count, "", low=1, place="--count")
    decls = {d.name: d for d in cfg.peripherals}
    bus = None
    if args.zenoh_listen:
        from vaplan.rosfuse.bus import ZenohBus

        bus = ZenohBus(listen=args.zenoh_listen)
    bridge = Bridge(cfg, port=args.port, bus=bus)
    stop = threading.Event()
    old = _signals(stop)
    try:
        _open(bridge, args, wait_s=args.wait)
        seen = 0
        out = sys.stdout
        while not stop.is_set():
            for m in bridge.poll():
                out.write(json.dumps(m.to_dict() if args.layout else decls[m.name].record(m)) + "\n")
                seen += 1
                if args.count is not None and seen >= args.count:
                    stop.set()
                    break
            out.flush()
        stats = bridge.stats()
        out.write(json.dumps({"packets": stats.packets, "malformed": stats.malformed}) + "\n")
        out.flush()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        bridge.close()
        if bus is not None:
            bus.close()
    return 0


def _fake_device(args: argparse.Namespace) -> int:
    from vaplan.rosfuse.config import load_config
    from vaplan.rosfuse.fake import FakeDevice

    cfg = load_config(args.config)
    if args.count is not None:
        check_int(args.count, "", low=1, place="--count")
    controls = {d.name: d for d in cfg.controls}
    stop = threading.Event()
    old = _signals(stop)
    try:
        with FakeDevice(cfg, rate=args.rate, link=args.link) as dev:
            print(dev.link or dev.path, flush=True)  # what to open: give it to --port
            names = ", ".join(d.name for d in cfg.peripherals) or "no peripherals"
            print(f"vaplan rosfuse fake-device: {dev.path}{f' (linked from {dev.link})' if dev.link else ''}: "
                  f"{names} at {args.rate:g} Hz; stop with Ctrl-C", file=sys.stderr, flush=True)
            dev.run(stop, count=args.count,
                    on_control=lambda m: print(json.dumps(controls[m.name].record(m)), flush=True))
            print(json.dumps(dev.stats().to_dict()), flush=True)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def _signals(stop: threading.Event) -> dict:
    def on_signal(signum, frame) -> None:
        stop.set()

    return {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}


def _bridge(args: argparse.Namespace) -> int:
    from vaplan.rosfuse.bridge import Bridge
    from vaplan.rosfuse.bus import peripheral_topic
    from vaplan.rosfuse.config import load_config

    cfg = load_config(args.config)
    stop = threading.Event()
    old = _signals(stop)
    bus: Ros1Bus | Ros2Bus | None = None
    try:
        probe = Bridge(cfg, port=args.port)  # a missing device is bad input before any node starts
        try:
            _open(probe, args, wait_s=args.wait)
        finally:
            probe.close()
        if args.bus == "ros1":
            from vaplan.ros.ros1 import Ros1Bus, master_uri

            bus = Ros1Bus(args.node, stop=stop)
            where = f"ros1 master {master_uri()}"
        else:
            from vaplan.ros.ros2 import Ros2Bus

            ros2 = Ros2Bus(domain=args.domain, config=args.cyclone_config)
            bus, where = ros2, f"ros2 domain {ros2.domain}"
        bridge = Bridge(cfg, port=args.port, bus=bus)
        try:
            _open(bridge, args, wait_s=max(args.wait, 2.0))
            for d in cfg.peripherals:
                bus.advertise(peripheral_topic(d.name))
            print(f"vaplan rosfuse bridge: {bridge.port} <-> {where}", file=sys.stderr, flush=True)
            bridge.run(stop)
            stats = bridge.stats()
            print(json.dumps({"packets": stats.packets, "malformed": stats.malformed}), flush=True)
        finally:
            bridge.close()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if bus is not None:
            bus.close()
    return 0


def _send(args: argparse.Namespace) -> int:
    from vaplan.rosfuse.bridge import Bridge
    from vaplan.rosfuse.config import load_config
    from vaplan.rosfuse.protocol import Message, encode

    cfg = load_config(args.config)
    name, *values = args.control
    decl = cfg.control(name)
    try:
        encode(decl, values)
        msg = Message.from_values(decl, values, stamp=time.time())
    except ValueError as exc:
        raise InputError(str(exc), source=args.config, place=f"--control {name}") from None
    bridge = Bridge(cfg, port=args.port)
    try:
        _open(bridge, args)
        bridge.send(name, values)
    finally:
        bridge.close()
    print(json.dumps(decl.record(msg)), flush=True)
    return 0
