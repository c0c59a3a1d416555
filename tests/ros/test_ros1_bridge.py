"""The ROSFuse bridge on ROS 1, end to end with real processes: the host-built C MCU (or the fake
device, ``vaplan rosfuse fake-device``) on a pty -> ``vaplan rosfuse bridge --bus ros1`` -> a rospy
subscriber in another process; controls published from other processes (``rostopic pub``
included) reach the device byte for byte."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from ros_helpers import (
    HERE,
    LED,
    PY,
    VAPLAN,
    FakeDevice,
    read_packet,
    stop,
    topic_publishers,
    write_config,
)

from support import wait_until
from vaplan.rosfuse.config import load_config
from vaplan.rosfuse.fake import fake_values
from vaplan.rosfuse.protocol import Declaration, encode

pytestmark = pytest.mark.slow


def start_bridge(cfg, env, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([*VAPLAN, "rosfuse", "bridge", str(cfg), "--bus", "ros1", *extra], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def listen(env, topic: str, count: int) -> subprocess.Popen:
    return subprocess.Popen([PY, str(HERE / "ros1_listen.py"), topic, str(count)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def expected_block(i: int, rnd: int) -> tuple[list[int], list[float]]:
    """What rosfuse_host's block_<i+1> sends in round ``rnd``, as the Fig. 4.12 arrays: member k at
    index k of int_members (k < 7, k = 13) or float_members (7 <= k < 13, as float32 after the
    7-digit text the C library writes), 0 elsewhere."""
    ints = [(rnd * 7 + k * 13 + i) % 1024 if k < 7 or k == 13 else 0 for k in range(14)]
    floats = []
    for k in range(14):
        f32 = np.float32(np.float32(rnd % 1000) * np.float32(0.01)) - np.float32(k)
        floats.append(float(np.float32(float(f"{float(f32):.7g}"))) if 7 <= k < 13 else 0.0)
    return ints, floats


def test_mcu_to_rospy_subscriber_values_equal(rosfuse_host, pty_pair, tmp_path, ros_env, rosmaster):
    cfg = write_config(tmp_path, pty_pair.path)
    bridge = start_bridge(cfg, ros_env)
    sub = None
    try:
        wait_until(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), timeout=20,
                   what="the bridge's publisher")
        sub = listen(ros_env, "/rosfuse/peripheral/block_1", 30)
        assert sub.stderr.readline().strip() == "subscribed"
        assert sub.stderr.readline().strip() == "connected"  # to the bridge's publisher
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
            assert m["data_types"] == [2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2] and m["strings"] == [""] * 14
            rnd = (m["ints"][0] * inv7) % 1024
            ints, floats = expected_block(0, rnd)
            assert m["ints"] == ints and m["floats"] == floats
            assert m["stamp"] > 1e9  # host time of receipt
            rounds.append(rnd)
        assert rounds == list(range(rounds[0], rounds[0] + 30))  # in order, none lost
    finally:
        out, err = stop(bridge)
        if sub is not None:
            stop(sub, timeout=10)
    assert bridge.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["packets"] >= 30 and summary["malformed"] == 0


def test_control_from_another_process_reaches_the_device_byte_exact(pty_pair, tmp_path, ros_env, rosmaster):
    cfg = write_config(tmp_path, pty_pair.path, LED)
    bridge = start_bridge(cfg, ros_env)
    try:
        wait_until(lambda: any("rosfuse_bridge" in n for n in _subscribers(rosmaster, "/rosfuse/control/led")),
                   timeout=20, what="the bridge's control subscriber")
        # rostopic (Debian's own python) finds rosfuse_msgs through ROS_PACKAGE_PATH alone; the
        # arrays in the Fig. 4.12 layout: member i at index i of its type's array
        env = {**ros_env, **_ros_package_path(ros_env)}
        env.pop("PYTHONPATH")
        pub = subprocess.run(
            ["rostopic", "pub", "-1", "/rosfuse/control/led", "rosfuse_msgs/Control",
             "{name: led, number_members: 3, data_types: [0, 1, 2], float_members: [-2.25, 0, 0],"
             " string_members: ['', 'a,b&c\\d', ''], int_members: [0, 0, -7]}"],
            env=env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        got = read_packet(pty_pair.master)
        assert got == b"&led,-2.25,a\\cb\\ac\\\\d,-7\n"
        assert got == encode(Declaration("led", (0, 1, 2), kind="control"), [-2.25, "a,b&c\\d", -7])
        # a Control whose arrays break the layout (the int array holding the int members only, as
        # if packed) is dropped: the next packet the device sees is the relays control below
        pub = subprocess.run(
            ["rostopic", "pub", "-1", "/rosfuse/control/led", "rosfuse_msgs/Control",
             "{name: led, number_members: 3, data_types: [0, 1, 2], float_members: [1.5], string_members: ['x'],"
             " int_members: [2]}"], env=env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        # from a vaplan (rospy, venv) process, which stays up until the device has the packet
        script = ("import sys, time\nfrom vaplan.ros.ros1 import init_node, shutdown\ninit_node('ctl')\n"
                  "import rospy\nfrom rosfuse_msgs.msg import Control\n"
                  "p = rospy.Publisher('/rosfuse/control/relays', Control, queue_size=1, latch=True)\n"
                  "p.publish(Control(name='relays', number_members=3, data_types=[2, 2, 2], int_members=[1, 0, 1]))\n"
                  "end = time.monotonic() + 60\n"
                  "while not p.get_num_connections() and time.monotonic() < end:\n    time.sleep(0.01)\n"
                  "sys.stdin.read()\nshutdown()\n")
        ctl = subprocess.Popen([PY, "-c", script], env=ros_env, stdin=subprocess.PIPE, text=True)
        try:
            assert read_packet(pty_pair.master, timeout=60) == b"&relays,1,0,1\n"
        finally:
            ctl.communicate("", timeout=60)
        assert ctl.returncode == 0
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


def _round_of(decl: Declaration, index: int, ints: list[int], floats: list[float]) -> int:
    """The fake device's round whose values these arrays hold (Fig. 4.12 layout, floats as float32)."""
    for rnd in range(100_000):
        want = fake_values(decl, index, rnd)
        if all((ints[k] == v) if t == 2 else (floats[k] == float(np.float32(v)))
               for k, (t, v) in enumerate(zip(decl.data_types, want, strict=True))):
            return rnd
    raise AssertionError(f"no round of the fake device sends {ints} / {floats}")


def test_rostopic_echo_decodes_with_ros_package_path(tmp_path, ros_env, rosmaster):
    link = tmp_path / "ttyFAKE"
    cfg = write_config(tmp_path, str(link))
    env = {**ros_env, **_ros_package_path(ros_env)}
    env.pop("PYTHONPATH")
    with FakeDevice(cfg, "--link", str(link), "--rate", "20", env=ros_env):
        bridge = start_bridge(cfg, ros_env)
        try:
            wait_until(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), timeout=20,
                       what="the bridge's publisher")
            echo = subprocess.run(["rostopic", "echo", "-n", "1", "/rosfuse/peripheral/block_1"], env=env,
                                  capture_output=True, text=True, timeout=60)
        finally:
            stop(bridge)
    import yaml

    msg = yaml.safe_load(echo.stdout.split("---")[0])
    assert msg["name"] == "block_1" and msg["number_members"] == 14
    ints, floats = msg["int_members"], msg["float_members"]
    assert len(ints) == len(floats) == len(msg["string_members"]) == 14  # one element per member
    assert ints[7:13] == [0] * 6 and floats[:7] == [0.0] * 7 and floats[13] == 0.0
    decl = load_config(cfg).peripheral("block_1")
    assert _round_of(decl, 0, ints, floats) >= 0


def test_bridge_survives_master_restart_and_replug(tmp_path, ros_env, rosmaster):
    link = tmp_path / "ttyROSFUSE"  # a stable name like /dev/serial/by-id/...
    cfg = write_config(tmp_path, str(link))
    decl = load_config(cfg).peripheral("block_1")
    first = FakeDevice(cfg, "--link", str(link), "--rate", "20", env=ros_env)
    bridge = start_bridge(cfg, ros_env)

    def receive(count: int = 3) -> list[dict]:
        sub = listen(ros_env, "/rosfuse/peripheral/block_1", count)
        try:
            out = sub.communicate(timeout=60)[0]
        finally:
            stop(sub, timeout=10)
        return [json.loads(line) for line in out.splitlines()]

    try:
        wait_until(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), timeout=20,
                   what="the bridge's publisher")
        assert len(receive()) == 3
        old_pid = rosmaster.pid()
        rosmaster.restart()  # a new master knows nothing of the bridge ...
        assert rosmaster.pid() != old_pid
        wait_until(lambda: topic_publishers(rosmaster, "/rosfuse/peripheral/block_1"), timeout=30,
                   what="the bridge to re-register")  # ... until the bridge registers again
        assert len(receive()) == 3
        first.stop()  # unplugged: the pty is gone and so is the link
        assert not link.is_symlink()
        second = FakeDevice(cfg, "--link", str(link), "--rate", "20", env=ros_env)  # replugged, same name
        try:
            got = receive()
        finally:
            second.stop()
        assert len(got) == 3
        rounds = [_round_of(decl, 0, m["ints"], m["floats"]) for m in got]
        assert rounds == list(range(rounds[0], rounds[0] + 3))  # the new device's stream, in order
    finally:
        if first.proc.poll() is None:
            first.stop()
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
