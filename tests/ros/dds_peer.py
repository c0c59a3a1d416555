"""A ROS 2 (DDS) peer in its own process.

    python dds_peer.py listen TOPIC COUNT         # print COUNT messages as JSON lines
    python dds_peer.py publish TOPIC MESSAGE_JSON # publish once a reader has matched
"""

import json
import sys
import threading
import time

from vaplan.ros.ros2 import Ros2Bus
from vaplan.rosfuse.protocol import Message


def main() -> int:
    what, topic = sys.argv[1], sys.argv[2]
    bus = Ros2Bus()
    try:
        if what == "listen":
            count, got, done = int(sys.argv[3]), [], threading.Event()

            def on(m: Message) -> None:
                if len(got) < count:
                    got.append(m)
                    print(json.dumps({**m.to_dict(), "mono": time.monotonic()}), flush=True)
                if len(got) >= count:
                    done.set()

            bus.subscribe(topic, on)
            print("subscribed", file=sys.stderr, flush=True)
            return 0 if done.wait(60) else 1
        m = Message.from_dict(json.loads(sys.argv[3]))
        if not bus.wait_matched(topic, 30):
            return 1
        bus.publish(topic, m)
        from cyclonedds.util import duration

        # reliable: stay until the matched reader has acknowledged the sample
        return 0 if bus.advertise(topic).wait_for_acks(duration(seconds=30)) else 1
    finally:
        bus.close()


if __name__ == "__main__":
    raise SystemExit(main())
