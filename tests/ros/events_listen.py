"""A rospy subscriber of ``/vaplan/events`` in its own process: print each event's ``[kind, trial_id]``
as a JSON line until SIGINT.

    python events_listen.py

It prints "subscribed" on stderr once registered with the master. Messages of one publisher arrive
in order, so once it has printed a trial's ``trial-end`` every earlier event has been delivered to the
topic's subscribers.
"""

import json
import sys

from vaplan.ros.ros1 import init_node


def main() -> int:
    init_node("test_events_listener")
    import rospy
    from vaplan_msgs.msg import Event

    rospy.Subscriber("/vaplan/events", Event, lambda m: print(json.dumps([m.kind, m.trial_id]), flush=True),
                     queue_size=10000)
    print("subscribed", file=sys.stderr, flush=True)
    rospy.spin()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
