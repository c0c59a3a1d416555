"""Publish/subscribe: in-process, and Zenoh on loopback for real (the ROS buses: tests/ros)."""

from __future__ import annotations

import socket
import threading
import time

from conftest import write_config
from support import wait_until
from vaplan.rosfuse.bridge import Bridge
from vaplan.rosfuse.bus import (
    FanoutBus,
    LocalBus,
    ZenohBus,
    control_topic,
    peripheral_topic,
)
from vaplan.rosfuse.config import load_config
from vaplan.rosfuse.fake import FakeDevice, fake_values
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


def test_zenoh_loopback_bridge(tmp_path):
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    cfg = load_config(write_config(tmp_path, "/dev/null-not-used"))
    server = ZenohBus(listen=[endpoint])
    client = ZenohBus(connect=[endpoint])
    got: list[Message] = []
    ev = threading.Event()

    def on(m: Message) -> None:
        got.append(m)
        ev.set()

    try:
        client.subscribe(peripheral_topic("block_1"), on)
        with FakeDevice(cfg) as device, Bridge(cfg, bus=server, port=device.path) as bridge:
            bridge.open()
            deadline = time.monotonic() + 15
            while not ev.is_set() and time.monotonic() < deadline:  # until the peers have met
                device.play_round()
                bridge.poll()
                ev.wait(0.1)
            assert got, "no message crossed zenoh"
            m = got[0]
            decl = cfg.peripheral("block_1")
            assert m.name == "block_1" and m.stamp > 0 and m.number_members == 14
            assert any(m == Message.from_values(decl, fake_values(decl, 0, r), stamp=m.stamp)
                       for r in range(device.rounds))  # the Fig. 4.12 arrays crossed as they were
            # a control published by a non-ROS process reaches the serial port
            client.publish(control_topic("relays"), Message.from_values(RELAYS, [1, 1, 0]))
            controls: list[Message] = []
            wait_until(lambda: controls.extend(device.receive(0.1)) or controls, timeout=10, what="the control")
            assert [c.values() for c in controls] == [[1, 1, 0]] and device.stream.malformed == 0
    finally:
        client.close()
        server.close()
