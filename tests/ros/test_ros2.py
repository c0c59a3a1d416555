"""ROS 2 on the DDS wire without rclpy: names, CDR bytes against a plain encoder, and the bridge
between real processes over a loopback-only Cyclone DDS configuration."""

from __future__ import annotations

import json
import os
import random
import struct
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ros_helpers import HERE, LED, PY, VAPLAN, FakeDevice, stop, write_config

from support import require
from vaplan.rosfuse.config import load_config
from vaplan.rosfuse.fake import fake_values


def _have_cyclone() -> bool:
    try:
        import cyclonedds  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(autouse=True)
def _cyclone():
    require(_have_cyclone(), "cyclonedds (pip install 'vaplan[ros]')")


@pytest.fixture
def dds_env(msgs_dir):
    """A DDS domain of its own per test, this tree's vaplan."""
    from ros_helpers import SRC

    return {**os.environ, "ROS_DOMAIN_ID": str(random.randint(20, 200)), "VAPLAN_ROS1_MSGS_DIR": msgs_dir,
            "PYTHONPATH": str(SRC), "CYCLONEDDS_URI": ""}


def test_names_follow_rmw_cyclonedds():
    from vaplan.ros.ros2 import cyclone_config, dds_topic, ros2_qos, ros2_types

    t = ros2_types()
    assert t["Peripheral"].__idl_typename__ == "rosfuse_msgs::msg::dds_::Peripheral_"
    assert t["Control"].__idl_typename__ == "rosfuse_msgs::msg::dds_::Control_"
    assert t["Header"].__idl_typename__ == "std_msgs::msg::dds_::Header_"
    assert t["Time"].__idl_typename__ == "builtin_interfaces::msg::dds_::Time_"
    assert dds_topic("rosfuse/peripheral/block_1") == "rt/rosfuse/peripheral/block_1"
    assert dds_topic("/rosfuse/control/relays") == "rt/rosfuse/control/relays"
    q = str(ros2_qos())
    assert "Reliable" in q and "Volatile" in q and "KeepLast(depth=10)" in q
    cfg = cyclone_config()
    assert "<AllowMulticast>false</AllowMulticast>" in cfg and 'Peer Address="127.0.0.1"' in cfg


def _cdr(stamp_sec, stamp_nsec, frame, name, types, floats, strings, ints) -> bytes:
    """Plain XCDR1 little-endian encoder of the Fig. 4.12 message (the reference)."""
    body = bytearray()

    def put(fmt: str, v) -> None:  # 4-byte primitives, aligned to 4 from the body's start
        body.extend(b"\x00" * (-len(body) % 4))
        body.extend(struct.pack(fmt, v))

    def string(s: str) -> None:
        b = s.encode() + b"\x00"
        put("<I", len(b))
        body.extend(b)

    put("<i", stamp_sec)
    put("<I", stamp_nsec)
    string(frame)
    string(name)
    put("<i", len(types))
    for seq, fmt in ((types, "<i"), (floats, "<f")):
        put("<I", len(seq))
        for v in seq:
            put(fmt, v)
    put("<I", len(strings))
    for x in strings:
        string(x)
    put("<I", len(ints))
    for v in ints:
        put("<i", v)
    return b"\x00\x01\x00\x00" + bytes(body)  # encapsulation CDR_LE, options 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from([0, 1, 2]), max_size=8),
       st.data(), st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))
def test_cdr_bytes_equal_a_plain_encoder(types, data, sec, nsec):
    from vaplan.ros.ros2 import ros2_types

    t = ros2_types()
    f32 = st.floats(width=32, allow_nan=False)
    # Fig. 4.12: every array has one element per member, member i at index i of its type's array
    floats = [data.draw(f32) if c == 0 else 0.0 for c in types]
    strings = [data.draw(st.text(max_size=6)) if c == 1 else "" for c in types]
    ints = [data.draw(st.integers(-(2**31), 2**31 - 1)) if c == 2 else 0 for c in types]
    name = data.draw(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,10}", fullmatch=True))
    msg = t["Peripheral"](header=t["Header"](stamp=t["Time"](sec=sec, nanosec=nsec), frame_id=""), name=name,
                          number_members=len(types), data_types=types, float_members=floats,
                          string_members=strings, int_members=ints)
    ref = _cdr(sec, nsec, "", name, types, floats, strings, ints)
    assert msg.serialize() == ref  # vaplan's struct encoder (what the writer sends)
    assert msg.__idl__.serialize(msg, use_version_2=False) == ref  # cyclonedds' own serializer
    back = t["Peripheral"].deserialize(ref)  # vaplan's struct decoder (what the reader uses)
    assert back == t["Peripheral"].__idl__.deserialize(ref)  # cyclonedds' own
    assert back.int_members == ints and back.string_members == strings and back.name == name
    assert back.float_members == floats and back.header.stamp.nanosec == nsec
    from vaplan.ros.ros2 import from_ros2, to_ros2

    m = from_ros2(back)  # refuses anything but the Fig. 4.12 layout
    again = to_ros2(m, t["Peripheral"])
    assert (again.float_members, again.string_members, again.int_members) == (floats, strings, ints)


@pytest.mark.slow
def test_bridge_ros2_between_processes(tmp_path, dds_env):
    link = tmp_path / "ttyFAKE"
    cfg = write_config(tmp_path, str(link), LED)
    device = FakeDevice(cfg, "--link", str(link), "--rate", "20", env=dds_env)
    bridge = subprocess.Popen([*VAPLAN, "rosfuse", "bridge", str(cfg), "--bus", "ros2"], env=dds_env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        sub = subprocess.run([PY, str(HERE / "dds_peer.py"), "listen", "rosfuse/peripheral/block_1", "3"],
                             env=dds_env, capture_output=True, text=True, timeout=90)
        assert sub.returncode == 0, sub.stderr
        msgs = [json.loads(line) for line in sub.stdout.splitlines()]
        assert len(msgs) == 3
        decl = load_config(cfg).peripheral("block_1")
        rounds = []
        for m in msgs:
            assert m["name"] == "block_1" and m["number_members"] == 14 and m["stamp"] > 1e9
            # Fig. 4.12 on the DDS wire: one element per member in every array
            assert len(m["int_members"]) == len(m["float_members"]) == len(m["string_members"]) == 14
            rnd = next(r for r in range(100_000) if fake_values(decl, 0, r)[0] == m["int_members"][0]
                       and np.float32(fake_values(decl, 0, r)[7]) == np.float32(m["float_members"][7]))
            want = fake_values(decl, 0, rnd)
            assert m["int_members"] == [v if t == 2 else 0 for v, t in zip(want, decl.data_types, strict=True)]
            assert m["float_members"] == [float(np.float32(v)) if t == 0 else 0.0
                                          for v, t in zip(want, decl.data_types, strict=True)]
            rounds.append(rnd)
        assert rounds == list(range(rounds[0], rounds[0] + 3))
        ctl = {"name": "led", "data_types": [0, 1, 2], "float_members": [0.75, 0, 0],
               "string_members": ["", "x,y", ""], "int_members": [0, 0, 3]}
        pub = subprocess.run([PY, str(HERE / "dds_peer.py"), "publish", "rosfuse/control/led", json.dumps(ctl)],
                             env=dds_env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        device.next_control()
    finally:
        out, err = stop(bridge)
        controls, summary = device.stop()
    assert bridge.returncode == 0, err
    assert json.loads(out.strip().splitlines()[-1])["malformed"] == 0
    # the device received the control as its packet, every field where the declaration puts it
    assert [c["fields"] for c in controls] == [{"m0": {"value": 0.75, "unit": None},
                                                "m1": {"value": "x,y", "unit": None},
                                                "m2": {"value": 3, "unit": None}}]
    assert summary["controls"] == 1 and summary["malformed"] == 0
