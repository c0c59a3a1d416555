"""Publish/subscribe: in-process, and Zenoh on loopback for real (the ROS buses: tests/ros)."""

from __future__ import annotations

import os
import select
import socket
import threading
import time

from conftest import write_config
from vaplan.rosfuse.bridge import Bridge
from vaplan.rosfuse.bus import (
    FanoutBus,
    LocalBus,
    ZenohBus,
    control_topic,
    peripheral_topic,
)
from vaplan.rosfuse.config import load_config
from vaplan.rosfuse.protocol import Declaration, Message

RELAYS = Declaration("relays", (2, 2, 2), kind="control")


def test_local_bus_exact_and_prefix():
    bus = LocalBus()
    exact, prefix = [], []
    sub = bus.subscribe(peripheral_topic("a"), exact.append)
    bus.subscribe("rosfuse/peripheral/**", prefix.append)
    m = Message("a", (2,), int_members=(1,))
    bus.publish(peripheral_topic("a"), m)
    bus.publish(peripheral_topic("b"), m)
    bus.publish(control_topic("a"), m)
    assert exact == [m] and prefix == [m, m]
    sub.close()
    bus.publish(peripheral_topic("a"), m)
    assert exact == [m]
    both = FanoutBus(LocalBus(), bus)
    both.publish(peripheral_topic("a"), m)
    assert len(prefix) == 4


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_zenoh_loopback_bridge(pty_pair, tmp_path):
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    cfg = load_config(write_config(tmp_path, pty_pair.path))
    server = ZenohBus(listen=[endpoint])
    client = ZenohBus(connect=[endpoint])
    got: list[Message] = []
    ev = threading.Event()

    def on(m: Message) -> None:
        got.append(m)
        ev.set()

    try:
        client.subscribe(peripheral_topic("block_1"), on)
        with Bridge(cfg, bus=server) as bridge:
            bridge.open()
            packet = b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\n"
            deadline = time.monotonic() + 15
            while not ev.is_set() and time.monotonic() < deadline:  # until the peers have met
                os.write(pty_pair.master, packet)
                bridge.poll()
                ev.wait(0.1)
            assert got, "no message crossed zenoh"
            m = got[0]
            assert m.name == "block_1" and m.int_members[2] == 120 and m.float_members[-1] == 9.81
            assert m.stamp > 0 and m.number_members == 14
            # a control published by a non-ROS process reaches the serial port
            client.publish(control_topic("relays"), Message.from_values(RELAYS, [1, 1, 0]))
            data = b""
            deadline = time.monotonic() + 10
            while b"\n" not in data and time.monotonic() < deadline:
                if select.select([pty_pair.master], [], [], 0.1)[0]:
                    data += os.read(pty_pair.master, 256)
            assert data == b"&relays,1,1,0\n"
    finally:
        client.close()
        server.close()
