"""ROS 2 topics on the DDS wire without rclpy: Cyclone DDS (PyPI ``cyclonedds``) speaking the
conventions of ``rmw_cyclonedds_cpp``, so a ROS 2 node sees the bridge's messages.

* Topic names: ROS 2 topic ``/rosfuse/peripheral/<name>`` is the DDS topic
  ``rt/rosfuse/peripheral/<name>`` (``rt/`` is ROS 2's prefix for topics).
* Type names: ``rosfuse_msgs/msg/Peripheral`` is the DDS type ``rosfuse_msgs::msg::dds_::Peripheral_``;
  the header is ``std_msgs::msg::dds_::Header_`` (``builtin_interfaces/Time`` stamp: ``int32 sec``,
  ``uint32 nanosec``; ``string frame_id``).
* Encoding: plain CDR (XCDR1), little-endian (encapsulation ``00 01``), as ROS 2 writes it.
* QoS: ROS 2's default profile: reliable, volatile, keep-last 10.

Only topics: ROS 2 services and actions over raw DDS depend on the rmw layer's request/reply
conventions (request ids in the sample, ``rq/``/``rr/`` topic pairs) and are left out.

:func:`cyclone_config` is the loopback-only configuration (no multicast; unicast discovery to
127.0.0.1) used unless ``config=`` or ``CYCLONEDDS_URI`` says otherwise; ``docs/ros.md`` shows one
for a LAN.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

from vaplan.errors import require
from vaplan.rosfuse.protocol import Message

__all__ = ["Ros2Bus", "cyclone_config", "dds_topic", "ros2_types", "ros2_qos"]

_TYPES: dict[str, Any] = {}
_DOMAINS: dict[int, Any] = {}  # Cyclone allows one Domain object per id and process
_DOMAINS_LOCK = threading.Lock()


def dds_topic(topic: str) -> str:
    """The DDS topic of a ROS 2 topic: ``rosfuse/peripheral/a`` or ``/rosfuse/peripheral/a`` ->
    ``rt/rosfuse/peripheral/a``."""
    return "rt/" + topic.lstrip("/")


def cyclone_config(*, interface: str = "127.0.0.1", peers: tuple[str, ...] = ("127.0.0.1",),
                   multicast: bool = False, max_participants: int = 32) -> str:
    """A Cyclone DDS configuration (XML): one interface, unicast discovery to ``peers``.

    The default is loopback only, no multicast: what the tests use.

    Examples
    --------
    >>> "AllowMulticast>false" in cyclone_config()
    True
    """
    peer_xml = "".join(f'<Peer Address="{p}"/>' for p in peers)
    return (
        '<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">'
        f'<General><Interfaces><NetworkInterface address="{interface}"/></Interfaces>'
        f"<AllowMulticast>{'true' if multicast else 'false'}</AllowMulticast></General>"
        "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
        f"<MaxAutoParticipantIndex>{max_participants}</MaxAutoParticipantIndex>"
        f"<Peers>{peer_xml}</Peers></Discovery>"
        "</Domain></CycloneDDS>"
    )


def ros2_types() -> dict[str, Any]:
    """The IDL classes: ``Time``, ``Header``, ``Peripheral``, ``Control`` (ROS 2 type names)."""
    if not _TYPES:
        require("cyclonedds", "ros")
        from vaplan.ros import _idl

        _TYPES.update({n: getattr(_idl, n) for n in _idl.__all__})
    return _TYPES


def ros2_qos(depth: int = 10):
    """ROS 2's default QoS profile: reliable, volatile, keep-last ``depth`` (10), XCDR1 data."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    return Qos(Policy.Reliability.Reliable(duration(milliseconds=100)), Policy.Durability.Volatile,
               Policy.History.KeepLast(depth), Policy.DataRepresentation(use_cdrv0_representation=True))


def to_ros2(message: Message, cls: type) -> Any:
    t = ros2_types()
    sec = int(message.stamp // 1)
    nsec = min(int(round((message.stamp - sec) * 1e9)), 999_999_999)
    return cls(header=t["Header"](stamp=t["Time"](sec=sec, nanosec=max(nsec, 0))), name=message.name,
               number_members=message.number_members, data_types=list(message.data_types),
               float_members=list(message.float_members), string_members=list(message.string_members),
               int_members=list(message.int_members))


def from_ros2(msg: Any) -> Message:
    """A ROS 2 ``Peripheral`` or ``Control`` sample as a :class:`~vaplan.rosfuse.protocol.Message`
    (``ValueError`` when its arrays break the Fig. 4.12 layout)."""
    return Message(name=msg.name, data_types=tuple(msg.data_types),
                   float_members=tuple(float(x) for x in msg.float_members),
                   string_members=tuple(msg.string_members), int_members=tuple(msg.int_members),
                   stamp=msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
                   number_members=msg.number_members)


class _Sub:
    def __init__(self, bus: Ros2Bus, reader: Any, thread: threading.Thread, stop: threading.Event):
        self._bus, self.reader, self.thread, self.stop = bus, reader, thread, stop

    def close(self) -> None:
        self.stop.set()
        if threading.current_thread() is not self.thread:
            self.thread.join(2.0)


class Ros2Bus:
    """The :class:`~vaplan.rosfuse.bus.Bus` of the bridge on ROS 2's DDS topics.

    Parameters
    ----------
    domain : int, optional
        DDS domain (``ROS_DOMAIN_ID``, default 0).
    config : str, optional
        Cyclone configuration: XML text or a file path; default ``CYCLONEDDS_URI`` when set, else
        :func:`cyclone_config` (loopback only).
    reader_depth : int
        History kept by this bus' readers. Writers use ROS 2's default (keep-last 10); history is
        not part of QoS matching, and a deeper reader history lets a briefly stalled Python process
        (GC, a loaded machine) catch up at 1 kHz without losing samples.
    """

    def __init__(self, *, domain: int | None = None, config: str | None = None, reader_depth: int = 1000):
        require("cyclonedds", "ros")
        from cyclonedds.domain import Domain, DomainParticipant

        self.domain = int(os.environ.get("ROS_DOMAIN_ID", "0")) if domain is None else domain
        if config is None:
            config = os.environ.get("CYCLONEDDS_URI") or cyclone_config()
        elif os.path.isfile(config):
            config = "file://" + os.path.abspath(config)
        with _DOMAINS_LOCK:
            if self.domain not in _DOMAINS:  # the first bus of a process configures its domain
                _DOMAINS[self.domain] = Domain(self.domain, config)
        self.participant = DomainParticipant(self.domain)
        self.qos = ros2_qos()
        self.reader_qos = ros2_qos(reader_depth)
        self._topics: dict[str, Any] = {}
        self._writers: dict[str, Any] = {}
        self._subs: list[_Sub] = []
        self.dropped = 0

    def _cls(self, topic: str) -> type:
        return ros2_types()["Control" if topic.lstrip("/").split("/")[1:2] == ["control"] else "Peripheral"]

    def _topic(self, topic: str) -> Any:
        from cyclonedds.topic import Topic

        t = self._topics.get(topic)
        if t is None:
            t = self._topics[topic] = Topic(self.participant, dds_topic(topic), self._cls(topic), qos=self.qos)
        return t

    def advertise(self, topic: str) -> Any:
        """Create the writer of ``topic`` now (discovery starts before the first message)."""
        from cyclonedds.pub import DataWriter

        w = self._writers.get(topic)
        if w is None:
            w = self._writers[topic] = DataWriter(self.participant, self._topic(topic), qos=self.qos)
        return w

    def publish(self, topic: str, message: Message) -> None:
        self.advertise(topic).write(to_ros2(message, self._cls(topic)))

    def subscribe(self, topic: str, callback: Callable[[Message], None]) -> _Sub:
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.sub import DataReader
        from cyclonedds.util import duration

        reader = DataReader(self.participant, self._topic(topic), qos=self.reader_qos)
        cond = ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any)
        ws = WaitSet(self.participant)
        ws.attach(cond)
        stop = threading.Event()

        def loop() -> None:
            while not stop.is_set():
                ws.wait(duration(milliseconds=100))
                for s in reader.take(N=256):
                    if not hasattr(s, "data_types"):  # an InvalidSample: a writer went away
                        continue
                    try:
                        m = from_ros2(s)
                    except ValueError:
                        self.dropped += 1
                        continue
                    callback(m)

        th = threading.Thread(target=loop, name=f"vaplan-dds-{topic}", daemon=True)
        sub = _Sub(self, reader, th, stop)
        th.start()
        self._subs.append(sub)
        return sub

    def wait_matched(self, topic: str, timeout: float = 10.0) -> bool:
        """Wait until a reader of ``topic`` (on another participant) has matched this bus' writer."""
        from cyclonedds.core import DDSException

        w = self.advertise(topic)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                if w.get_matched_subscriptions():
                    return True
            except DDSException:
                pass
            time.sleep(0.05)
        return False

    def close(self) -> None:
        for s in self._subs:
            s.close()
        self._subs.clear()
        self._writers.clear()
        self._topics.clear()
