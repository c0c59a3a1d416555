"""An operator console in its own process, talking to a ROS executive through its topics.

    python operator_driver.py LEVEL   # publish A_L = LEVEL, then answer every prompt with "ok",
                                      # holding and resuming once at the first prompt; print each
                                      # state as a JSON line until the status is finished
"""

import json
import sys
import threading
import time

from vaplan.ros.ros1 import init_node, shutdown


def main() -> int:
    level = int(sys.argv[1])
    init_node("test_operator")
    import rospy
    from std_msgs.msg import Int32, String
    from vaplan_msgs.msg import State

    answer = rospy.Publisher("/vaplan/answer", String, queue_size=10)
    command = rospy.Publisher("/vaplan/command", String, queue_size=10)
    lv = rospy.Publisher("/vaplan/autonomy_level", Int32, queue_size=1, latch=True)
    done = threading.Event()
    held = [False]
    answered = set()

    def on_state(s) -> None:
        print(json.dumps({"status": s.status, "node": s.node, "mode": s.mode, "level": s.level,
                          "plan": list(s.plan), "prompt": s.prompt, "trial_id": s.trial_id}), flush=True)
        if s.prompt and (s.trial_id, s.node) not in answered:
            answered.add((s.trial_id, s.node))
            if not held[0]:
                held[0] = True
                command.publish(String("hold"))
                time.sleep(0.3)
                command.publish(String("resume"))
            answer.publish(String("ok"))
        if s.status in ("finished", "stopped"):
            done.set()

    rospy.Subscriber("/vaplan/state", State, on_state, queue_size=100)
    time.sleep(0.5)
    lv.publish(Int32(level))
    print("ready", file=sys.stderr, flush=True)
    ok = done.wait(90)
    shutdown()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
