"""An operator console in its own process, talking to a ROS executive through its topics.

    python operator_driver.py LEVEL   # publish A_L = LEVEL, then answer every prompt with "ok",
                                      # holding at the first prompt and resuming (then answering)
                                      # once the state shows the hold; print each state as a JSON
                                      # line until the status is finished

It prints "ready" on stderr once the master lists its publishers and subscriber.
"""

import json
import sys
import threading
import time

from vaplan.ros.ros1 import init_node, shutdown


def _wait_registered(node: str, publishes, subscribes, timeout: float = 30.0) -> None:
    """Wait until the master lists ``node`` as publisher and subscriber of those topics."""
    import rosgraph

    master = rosgraph.Master(node)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        pubs, subs, _ = master.getSystemState()
        if all(node in dict(pubs).get(t, ()) for t in publishes) and all(node in dict(subs).get(t, ()) for t in subscribes):
            return
        time.sleep(0.02)
    raise SystemExit(f"{node} is not registered with the master after {timeout:g} s")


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
    waiting = []  # the first prompt, answered once the executive has shown that it holds

    def on_state(s) -> None:
        print(json.dumps({"status": s.status, "node": s.node, "mode": s.mode, "level": s.level,
                          "plan": list(s.plan), "prompt": s.prompt, "trial_id": s.trial_id}), flush=True)
        if s.prompt and (s.trial_id, s.node) not in answered:
            answered.add((s.trial_id, s.node))
            if not held[0]:
                held[0] = True
                waiting.append(s.node)
                command.publish(String("hold"))
            else:
                answer.publish(String("ok"))
        if s.status == "holding" and waiting:
            waiting.clear()
            command.publish(String("resume"))
            answer.publish(String("ok"))
        if s.status in ("finished", "stopped"):
            done.set()

    rospy.Subscriber("/vaplan/state", State, on_state, queue_size=100)
    lv.publish(Int32(level))
    _wait_registered(rospy.get_name(), ("/vaplan/autonomy_level", "/vaplan/answer", "/vaplan/command"),
                     ("/vaplan/state",))
    print("ready", file=sys.stderr, flush=True)
    ok = done.wait(90)
    shutdown()
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
