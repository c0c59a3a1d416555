"""ROS 1 transport of the ROSFuse bridge: ``rosfuse_msgs/Peripheral`` and ``rosfuse_msgs/Control``
topics through rospy and a real ``rosmaster`` (thesis 4.1.10, 4.1.12, Fig. 4.12).

The bridge publishes each peripheral on ``/rosfuse/peripheral/<name>`` and subscribes to
``/rosfuse/control/<name>``; the master is ``ROS_MASTER_URI``. rospy does not register a node again
with a master that was restarted, so :class:`MasterWatch` polls the master's PID and re-registers
every publisher and subscriber of this process when it changes (subscribers are told the new
publisher list through the node's own ``publisherUpdate`` call, as the master would).
"""

from __future__ import annotations

import os
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Callable
from typing import Any

from vaplan.ros._debian import enable
from vaplan.ros.msgs import ros1_messages
from vaplan.rosfuse.protocol import Message

__all__ = ["Ros1Bus", "MasterWatch", "init_node", "shutdown", "to_ros", "from_ros", "master_uri"]

_node_lock = threading.Lock()
_watch: MasterWatch | None = None


def master_uri() -> str:
    """``ROS_MASTER_URI`` (default ``http://localhost:11311``)."""
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


def init_node(name: str, *, timeout: float | None = None, stop: threading.Event | None = None) -> bool:
    """Start this process' rospy node (once; later calls return at once) and its :class:`MasterWatch`.

    rospy blocks until the master answers; here that wait runs in a thread, so ``timeout`` seconds
    (``None``: forever) or ``stop`` end it. Returns whether the node is up.
    """
    global _watch
    enable()
    ros1_messages()
    import rospy

    with _node_lock:
        if _watch is None:
            ready = threading.Event()

            def start() -> None:
                try:
                    rospy.init_node(name, anonymous=False, disable_signals=True, log_level=rospy.WARN)
                except rospy.exceptions.ROSInitException:  # the process is exiting before a master came
                    return
                ready.set()

            threading.Thread(target=start, name="vaplan-rospy-init", daemon=True).start()
            _watch = MasterWatch(ready)
    w = _watch
    deadline = None if timeout is None else time.monotonic() + timeout
    while not w.ready.wait(0.05):
        if (stop is not None and stop.is_set()) or (deadline is not None and time.monotonic() > deadline):
            return False
    w.start()
    return True


def shutdown(reason: str = "done") -> None:
    """Shut this process' rospy node down (actionlib servers run non-daemon threads until then)."""
    if "rospy" in sys.modules:
        sys.modules["rospy"].signal_shutdown(reason)


def to_ros(message: Message, cls: type) -> Any:
    """A :class:`~vaplan.rosfuse.protocol.Message` as a ``rosfuse_msgs`` message of class ``cls``."""
    import rospy

    out = cls()
    out.header.stamp = rospy.Time.from_sec(max(message.stamp, 0.0))
    out.name = message.name
    out.number_members = message.number_members
    out.data_types = list(message.data_types)
    out.float_members = list(message.float_members)
    out.string_members = list(message.string_members)
    out.int_members = list(message.int_members)
    return out


def from_ros(msg: Any) -> Message:
    """A ``rosfuse_msgs/Peripheral`` or ``Control`` as a :class:`~vaplan.rosfuse.protocol.Message`
    (``ValueError`` when its arrays break the Fig. 4.12 layout: ``number_members`` elements each,
    member *i* at index *i* of its type's array, 0 / "" elsewhere)."""
    return Message(name=msg.name, data_types=tuple(msg.data_types),
                   float_members=tuple(float(x) for x in msg.float_members),
                   string_members=tuple(msg.string_members), int_members=tuple(msg.int_members),
                   stamp=msg.header.stamp.to_sec(), number_members=msg.number_members)


class MasterWatch:
    """Re-register this node's topics with a restarted master (polls ``getPid`` every ``period`` s)."""

    def __init__(self, ready: threading.Event, *, period: float = 0.5):
        self.ready = ready
        self.period = period
        self.restarts = 0
        self._thread: threading.Thread | None = None
        self._pid: int | None = None

    def start(self) -> None:
        with _node_lock:
            if self._thread is None:
                self._pid = self._master_pid()
                self._thread = threading.Thread(target=self._run, name="vaplan-master-watch", daemon=True)
                self._thread.start()

    @staticmethod
    def _master_pid() -> int | None:
        try:
            with xmlrpc.client.ServerProxy(master_uri()) as proxy:
                code, _msg, pid = proxy.getPid("/vaplan_watch")
            return int(pid) if code == 1 else None
        except (OSError, xmlrpc.client.Error):
            return None

    def _run(self) -> None:
        import rospy

        while not rospy.core.is_shutdown():
            time.sleep(self.period)
            pid = self._master_pid()
            if pid is not None and pid != self._pid:
                try:
                    self._reregister()
                except (OSError, xmlrpc.client.Error) as exc:
                    print(f"vaplan: re-registering with the master failed: {exc}", file=sys.stderr)
                    continue
                self.restarts += 1
            if pid is not None:
                self._pid = pid

    @staticmethod
    def _reregister() -> None:
        import rospy
        from rospy.impl.registration import get_topic_manager

        me, uri = rospy.get_name(), rospy.get_node_uri()
        tm = get_topic_manager()
        with xmlrpc.client.ServerProxy(master_uri()) as master, xmlrpc.client.ServerProxy(uri) as node:
            for topic, type_ in tm.get_publications():
                master.registerPublisher(me, topic, type_, uri)
            for topic, type_ in tm.get_subscriptions():
                code, _msg, pubs = master.registerSubscriber(me, topic, type_, uri)
                if code == 1:
                    node.publisherUpdate("/master", topic, pubs)


class _Sub:
    """A subscription; made before the node is up, it subscribes once the node is."""

    def __init__(self) -> None:
        self.sub: Any = None
        self.closed = False

    def close(self) -> None:
        self.closed = True
        if self.sub is not None:
            self.sub.unregister()
            self.sub = None


class Ros1Bus:
    """The :class:`~vaplan.rosfuse.bus.Bus` of the bridge on ROS 1.

    Topics of the bus (``rosfuse/peripheral/<name>``, ``rosfuse/control/<name>``) become ROS names
    under ``/``; peripheral topics carry ``rosfuse_msgs/Peripheral``, control topics
    ``rosfuse_msgs/Control``. The node starts in a thread (rospy waits for the master); messages
    published before it is up are counted in ``dropped``.

    Parameters
    ----------
    node_name : str
        The ROS node name.
    queue_size : int
        rospy's outgoing queue per publisher.
    """

    def __init__(self, node_name: str = "rosfuse_bridge", *, queue_size: int = 100,
                 stop: threading.Event | None = None, wait: float | None = None):
        enable()
        ros1_messages()
        import rospy
        from rosfuse_msgs.msg import Control, Peripheral

        self._rospy, self._types = rospy, {"peripheral": Peripheral, "control": Control}
        self.queue_size = queue_size
        self.dropped = 0
        self._pubs: dict[str, Any] = {}
        self._subs: list[_Sub] = []
        self._pending: list[tuple[str, Callable[[Message], None], _Sub]] = []
        self._advertise: list[str] = []
        self._lock = threading.Lock()
        self.up = init_node(node_name, timeout=wait if wait is not None else 0.0, stop=stop)
        if not self.up:
            threading.Thread(target=self._wait_up, args=(node_name, stop), daemon=True).start()

    def _wait_up(self, node_name: str, stop: threading.Event | None) -> None:
        if init_node(node_name, stop=stop):
            with self._lock:
                self.up = True
                pending, self._pending = self._pending, []
                ads, self._advertise = self._advertise, []
            for topic in ads:
                self._publisher(topic)
            for topic, cb, handle in pending:
                if not handle.closed:
                    self._attach(topic, cb, handle)

    def _cls(self, topic: str) -> type:
        return self._types["control" if topic.split("/")[1:2] == ["control"] else "peripheral"]

    def advertise(self, topic: str) -> None:
        """Register the publisher of ``topic`` now (subscribers can connect before the first message)."""
        with self._lock:
            if not self.up:
                self._advertise.append(topic)
                return
        self._publisher(topic)

    def _publisher(self, topic: str) -> Any:
        pub = self._pubs.get(topic)
        if pub is None:
            pub = self._pubs[topic] = self._rospy.Publisher(
                "/" + topic, self._cls(topic), queue_size=self.queue_size, tcp_nodelay=True)
        return pub

    def publish(self, topic: str, message: Message) -> None:
        if not self.up:
            self.dropped += 1
            return
        self._publisher(topic).publish(to_ros(message, self._cls(topic)))

    def subscribe(self, topic: str, callback: Callable[[Message], None]) -> _Sub:
        handle = _Sub()
        with self._lock:
            if not self.up:
                self._pending.append((topic, callback, handle))
                return handle
        self._attach(topic, callback, handle)
        return handle

    def _attach(self, topic: str, callback: Callable[[Message], None], handle: _Sub) -> None:
        def on(msg: Any) -> None:
            try:
                m = from_ros(msg)
            except ValueError:
                self.dropped += 1
                return
            callback(m)

        handle.sub = self._rospy.Subscriber("/" + topic, self._cls(topic), on, queue_size=self.queue_size,
                                            tcp_nodelay=True)
        self._subs.append(handle)

    def close(self) -> None:
        for s in self._subs:
            s.close()
        self._subs.clear()
        for p in self._pubs.values():
            p.unregister()
        self._pubs.clear()
