"""A rospy subscriber in its own process: print each rosfuse_msgs message on TOPIC as a JSON line.

    python ros1_listen.py TOPIC COUNT

On stderr it says "subscribed" once registered with the master and "connected" once connected to a
publisher of the topic.
"""

import json
import os
import sys
import threading
import time

from vaplan.ros.ros1 import init_node, shutdown


def main() -> int:
    topic, count = sys.argv[1], int(sys.argv[2])
    init_node(f"test_listener_{os.getpid()}")
    import rospy
    from rosfuse_msgs.msg import Control, Peripheral

    cls = Control if "/control/" in topic else Peripheral
    done = threading.Event()
    seen = [0]

    def on(m) -> None:
        if done.is_set():
            return
        print(json.dumps({"name": m.name, "number_members": m.number_members, "data_types": list(m.data_types),
                          "floats": list(m.float_members), "strings": list(m.string_members),
                          "ints": list(m.int_members), "stamp": m.header.stamp.to_sec(),
                          "received": rospy.get_time(), "mono": time.monotonic()}), flush=True)
        seen[0] += 1
        if seen[0] >= count:
            done.set()

    sub = rospy.Subscriber(topic, cls, on, queue_size=10000, tcp_nodelay=True)
    print("subscribed", file=sys.stderr, flush=True)
    deadline = time.monotonic() + 60
    while not sub.get_num_connections() and time.monotonic() < deadline and not done.is_set():
        time.sleep(0.01)
    print("connected" if sub.get_num_connections() or done.is_set() else "not connected", file=sys.stderr, flush=True)
    done.wait(120)
    shutdown()
    return 0 if done.is_set() else 1


if __name__ == "__main__":
    raise SystemExit(main())
