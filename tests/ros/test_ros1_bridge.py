"""The ROSFuse bridge on ROS 1, end to end with real processes: the host-built C MCU on a pty ->
``vaplan rosfuse bridge --bus ros1`` -> a rospy subscriber in another process; controls published
from other processes (``rostopic pub`` included) reach the device byte for byte."""

from __future__ import annotations

import json
import os
import subprocess
import time

import numpy as np
import pytest
from ros_helpers import (
    HERE,
    LED,
    PY,
    VAPLAN,
    Pty,
    read_packet,
    stop,
    topic_publishers,
    wait_for,
    write_config,
)

from vaplan.rosfuse.protocol import Declaration, encode

pytestmark = pytest.mark.slow


def start_bridge(cfg, env, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([*VAPLAN, "rosfuse", "bridge", str(cfg), "--bus", "ros1", *extra], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def listen(env, topic: str, count: int) -> subprocess.Popen:
    return subprocess.Popen([PY, str(HERE / "ros1_listen.py"), topic, str(count)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def expected_block(i: int, rnd: int) -> tuple[list[int], list[float]]:
    """What rosfuse_host's block_<i+1> sends in round ``rnd`` (ints, then floats as float32 after the
    7-digit text the C library writes)."""
    ints = [(rnd * 7 + k * 13 + i) % 1024 for k in range(14) if k < 7 or k == 13]
    floats = []
    for k in range(7, 13):
        f32 = np.float32(np.float32(rnd % 1000) * np.float32(0.01)) - np.float32(k)
        floats.append(float(np.float32(float(f"{float(f32):.7g}"))))
    return ints, floats


def test_mcu_to_rospy_subscriber_values_equal(rosfuse_host, pty_pair, tmp_path, ros_env, rosmaster):
    cfg = write_config(tmp_path, pty_pair.path)
    bridge = start_bridge(cfg, ros_env)
    sub = None
    try:
        wait_for(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), what="the bridge's publisher")
        sub = listen(ros_env, "/rosfuse/peripheral/block_1", 30)
        assert sub.stderr.readline().strip() == "subscribed"
        time.sleep(0.5)  # let the subscriber connect to the bridge
        mcu = subprocess.Popen([str(rosfuse_host), "mcu", "--fd", str(pty_pair.master), "--blocks", "1",
                                "--rate", "100", "--count", "60", "--linger", "0.2"],
                               pass_fds=[pty_pair.master], stderr=subprocess.PIPE, text=True)
        out, _ = sub.communicate(timeout=60)
        mcu.communicate(timeout=20)
        msgs = [json.loads(line) for line in out.splitlines()]
        assert len(msgs) == 30
        inv7 = pow(7, -1, 1024)
        rounds = []
        for m in msgs:
            assert m["name"] == "block_1" and m["number_members"] == 14
            assert m["data_types"] == [2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2] and m["strings"] == []
            rnd = (m["ints"][0] * inv7) % 1024
            ints, floats = expected_block(0, rnd)
            assert m["ints"] == ints and m["floats"] == floats
            assert m["stamp"] > 1e9  # host time of receipt
            rounds.append(rnd)
        assert rounds == list(range(rounds[0], rounds[0] + 30))  # in order, none lost
    finally:
        out, err = stop(bridge)
        if sub is not None and sub.poll() is None:
            sub.kill()
    assert bridge.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["packets"] >= 30 and summary["malformed"] == 0


def test_control_from_another_process_reaches_the_device_byte_exact(pty_pair, tmp_path, ros_env, rosmaster):
    cfg = write_config(tmp_path, pty_pair.path, LED)
    bridge = start_bridge(cfg, ros_env)
    try:
        wait_for(lambda: any("rosfuse_bridge" in n for n in _subscribers(rosmaster, "/rosfuse/control/led")),
                 what="the bridge's control subscriber")
        # rostopic (Debian's own python) finds rosfuse_msgs through ROS_PACKAGE_PATH alone
        env = {**ros_env, **_ros_package_path(ros_env)}
        env.pop("PYTHONPATH")
        pub = subprocess.run(
            ["rostopic", "pub", "-1", "/rosfuse/control/led", "rosfuse_msgs/Control",
             "{name: led, number_members: 3, data_types: [0, 1, 2], float_members: [-2.25],"
             " string_members: ['a,b&c\\d'], int_members: [-7]}"],
            env=env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        got = read_packet(pty_pair.master)
        assert got == b"&led,-2.25,a\\cb\\ac\\\\d,-7\n"
        assert got == encode(Declaration("led", (0, 1, 2), kind="control"), [-2.25, "a,b&c\\d", -7])
        # and from a vaplan (rospy, venv) process
        script = ("import time\nfrom vaplan.ros.ros1 import init_node, shutdown\ninit_node('ctl')\nimport rospy\n"
                  "from rosfuse_msgs.msg import Control\n"
                  "p = rospy.Publisher('/rosfuse/control/relays', Control, queue_size=1, latch=True)\n"
                  "p.publish(Control(name='relays', number_members=3, data_types=[2, 2, 2], int_members=[1, 0, 1]))\n"
                  "time.sleep(2)\nshutdown()\n")
        subprocess.run([PY, "-c", script], env=ros_env, check=True, timeout=60)
        assert read_packet(pty_pair.master) == b"&relays,1,0,1\n"
    finally:
        out, err = stop(bridge)
    assert bridge.returncode == 0, err


def _subscribers(master, topic: str) -> list[str]:
    import xmlrpc.client

    with xmlrpc.client.ServerProxy(master.uri) as proxy:
        code, _msg, state = proxy.getSystemState("/test")
    return next((nodes for t, nodes in state[1] if t == topic), []) if code == 1 else []


def _ros_package_path(env) -> dict[str, str]:
    out = subprocess.run([*VAPLAN, "ros", "env"], env=env, capture_output=True, text=True, check=True).stdout
    k, _, v = out.strip().removeprefix("export ").partition("=")
    return {k: v.strip("'")}


def test_rostopic_echo_decodes_with_ros_package_path(pty_pair, tmp_path, ros_env, rosmaster):
    cfg = write_config(tmp_path, pty_pair.path)
    bridge = start_bridge(cfg, ros_env)
    env = {**ros_env, **_ros_package_path(ros_env)}
    env.pop("PYTHONPATH")
    echo = None
    try:
        wait_for(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), what="the bridge's publisher")
        echo = subprocess.Popen(["rostopic", "echo", "-n", "1", "/rosfuse/peripheral/block_1"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        end = time.monotonic() + 30
        while echo.poll() is None and time.monotonic() < end:
            os.write(pty_pair.master, b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.25,0.125,9.5,25\n")
            time.sleep(0.1)
        out = echo.communicate(timeout=10)[0]
        assert 'name: "block_1"' in out and "int_members: [1, 0, 120, 33, 40, 512, 600, 25]" in out
        assert "float_members: [0.5, -1.25, 90.0, 0.25, 0.125, 9.5]" in out
    finally:
        if echo is not None and echo.poll() is None:
            echo.kill()
        stop(bridge)


def test_bridge_survives_master_restart_and_replug(tmp_path, ros_env, rosmaster):
    link = tmp_path / "ttyROSFUSE"
    first = Pty()
    os.symlink(first.path, link)
    cfg = write_config(tmp_path, str(link))
    bridge = start_bridge(cfg, ros_env)
    packet = b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.25,0.125,9.5,25\n"

    def receive(pty: Pty, count: int = 3) -> list[dict]:
        sub = listen(ros_env, "/rosfuse/peripheral/block_1", count)
        try:
            assert sub.stderr.readline().strip() == "subscribed"
            end = time.monotonic() + 40
            while sub.poll() is None and time.monotonic() < end:
                os.write(pty.master, packet)
                time.sleep(0.05)
            out = sub.communicate(timeout=10)[0]
        finally:
            if sub.poll() is None:
                sub.kill()
        return [json.loads(line) for line in out.splitlines()]

    try:
        wait_for(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), what="the bridge's publisher")
        assert len(receive(first)) == 3
        old_pid = rosmaster.pid()
        rosmaster.restart()  # a new master knows nothing of the bridge ...
        assert rosmaster.pid() != old_pid
        wait_for(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), timeout=30,
                 what="the bridge to re-register")  # ... until the bridge registers again
        assert len(receive(first)) == 3
        first.close()  # unplug
        link.unlink()
        time.sleep(0.5)
        second = Pty()  # replug under the same stable name
        os.symlink(second.path, link)
        got = receive(second)
        assert len(got) == 3 and got[0]["ints"] == [1, 0, 120, 33, 40, 512, 600, 25]
        second.close()
    finally:
        out, err = stop(bridge)
    assert bridge.returncode == 0, err


def test_bridge_bad_config_is_one_line(tmp_path, ros_env):
    bad = tmp_path / "bad.cfg"
    bad.write_text("<SERIAL>\n<COM>/dev/null\n<BAUD>x\n")
    r = subprocess.run([*VAPLAN, "rosfuse", "bridge", str(bad), "--bus", "ros1"], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "bad.cfg" in r.stderr


@pytest.mark.parametrize("bus", ["ros1", "ros2"])
def test_bridge_absent_device_is_one_line(tmp_path, ros_env, bus):
    cfg = write_config(tmp_path, str(tmp_path / "nothing"))
    r = subprocess.run([*VAPLAN, "rosfuse", "bridge", str(cfg), "--bus", bus], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "cannot open" in r.stderr
