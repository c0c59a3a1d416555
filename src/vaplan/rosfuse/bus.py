"""Publish/subscribe for ROSFuse messages (thesis 4.1.12): the :class:`Bus` protocol and the
non-ROS buses.

The bridge publishes each peripheral on ``rosfuse/peripheral/<name>`` and listens for controls on
``rosfuse/control/<name>``. Every bus carries :class:`~vaplan.rosfuse.protocol.Message` objects.

* :class:`LocalBus` - callbacks in this process (tests, an embedded executive).
* :class:`ZenohBus` - ``eclipse-zenoh`` peers carrying the JSON of the Fig. 4.12 layout
  (:meth:`Message.to_dict`), so non-ROS processes can subscribe; :func:`zenoh_config` builds a
  loopback-only configuration without multicast scouting.
* ROS: :class:`vaplan.ros.ros1.Ros1Bus` (``rosfuse_msgs/Peripheral`` and ``Control`` through rospy)
  and :class:`vaplan.ros.ros2.Ros2Bus` (the same messages on ROS 2's DDS topics), ``docs/ros.md``.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Sequence
from typing import Protocol

from vaplan.errors import require
from vaplan.rosfuse.protocol import Message

__all__ = [
    "Bus",
    "Subscription",
    "LocalBus",
    "FanoutBus",
    "ZenohBus",
    "zenoh_config",
    "peripheral_topic",
    "control_topic",
]

PREFIX = "rosfuse"
Callback = Callable[[Message], None]


def peripheral_topic(name: str) -> str:
    """Topic of a peripheral's messages, ``rosfuse/peripheral/<name>``."""
    return f"{PREFIX}/peripheral/{name}"


def control_topic(name: str) -> str:
    """Topic the bridge listens on for a control, ``rosfuse/control/<name>``."""
    return f"{PREFIX}/control/{name}"


class Subscription(Protocol):
    def close(self) -> None: ...


class Bus(Protocol):
    """What the bridge needs from a transport."""

    def publish(self, topic: str, message: Message) -> None: ...

    def subscribe(self, topic: str, callback: Callback) -> Subscription: ...

    def close(self) -> None: ...


def _matches(pattern: str, topic: str) -> bool:
    if pattern.endswith("/**"):
        return topic == pattern[:-3] or topic.startswith(pattern[:-2])
    return pattern == topic


class _LocalSub:
    def __init__(self, bus: LocalBus, pattern: str, callback: Callback):
        self._bus, self.pattern, self.callback = bus, pattern, callback

    def close(self) -> None:
        with self._bus._lock:
            if self in self._bus._subs:
                self._bus._subs.remove(self)


class LocalBus:
    """In-process bus. Topics match exactly, or by prefix with a trailing ``/**``."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: list[_LocalSub] = []

    def publish(self, topic: str, message: Message) -> None:
        with self._lock:
            subs = [s for s in self._subs if _matches(s.pattern, topic)]
        for s in subs:
            s.callback(message)

    def subscribe(self, topic: str, callback: Callback) -> Subscription:
        sub = _LocalSub(self, topic, callback)
        with self._lock:
            self._subs.append(sub)
        return sub

    def close(self) -> None:
        with self._lock:
            self._subs.clear()


class _Multi:
    def __init__(self, subs: list[Subscription]):
        self._subs = subs

    def close(self) -> None:
        for s in self._subs:
            s.close()


class FanoutBus:
    """Publish to several buses at once; subscriptions listen on all of them."""

    def __init__(self, *buses: Bus):
        self.buses = buses

    def publish(self, topic: str, message: Message) -> None:
        for b in self.buses:
            b.publish(topic, message)

    def subscribe(self, topic: str, callback: Callback) -> Subscription:
        return _Multi([b.subscribe(topic, callback) for b in self.buses])

    def close(self) -> None:
        for b in self.buses:
            b.close()


def zenoh_config(*, listen: Sequence[str] = (), connect: Sequence[str] = ()) -> str:
    """A Zenoh peer configuration (JSON5) with explicit endpoints and no multicast or gossip scouting.

    Parameters
    ----------
    listen, connect : sequence of str
        Endpoints such as ``"tcp/127.0.0.1:7447"``.
    """
    cfg = {
        "mode": "peer",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    return json.dumps(cfg)


class ZenohBus:
    """Zenoh transport: one session; messages are the JSON of :meth:`Message.to_dict`.

    Parameters
    ----------
    listen, connect : sequence of str
        Zenoh endpoints, e.g. ``listen=["tcp/127.0.0.1:7447"]`` on the bridge and
        ``connect=["tcp/127.0.0.1:7447"]`` on subscribers.
    """

    def __init__(self, *, listen: Sequence[str] = (), connect: Sequence[str] = ()):
        zenoh = require("zenoh", "rosfuse")
        self._zenoh = zenoh
        self.session = zenoh.open(zenoh.Config.from_json5(zenoh_config(listen=listen, connect=connect)))
        self._subs: list = []

    def publish(self, topic: str, message: Message) -> None:
        self.session.put(topic, json.dumps(message.to_dict()))

    def subscribe(self, topic: str, callback: Callback) -> Subscription:
        def on_sample(sample) -> None:
            callback(Message.from_dict(json.loads(sample.payload.to_bytes())))

        sub = self.session.declare_subscriber(topic, on_sample)
        self._subs.append(sub)
        return _ZenohSub(sub)

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - already undeclared
                pass
        self._subs.clear()
        self.session.close()


class _ZenohSub:
    def __init__(self, sub):
        self._sub = sub

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - already undeclared
            pass
