"""The ROS 1 message packages: exactly the Fig. 4.12 layout, generated with genpy, reachable from
the virtualenv through the restricted Debian finder; Message <-> ROS round trips."""

from __future__ import annotations

import importlib.util
import io
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ros_helpers import PY, SRC, ros1_available

from support import require
from vaplan.rosfuse.protocol import Message

FIG_4_12 = ["header", "name", "number_members", "data_types", "float_members", "string_members", "int_members"]
TYPES_4_12 = ["std_msgs/Header", "string", "int32", "int32[]", "float32[]", "string[]", "int32[]"]


@pytest.fixture(autouse=True)
def _ros1(msgs_dir):
    require(ros1_available(), "ROS 1 (python3-rospy, python3-genpy, python3-actionlib)")
    from vaplan.ros.msgs import ros1_messages

    return ros1_messages()


def test_finder_serves_only_ros_modules():
    from vaplan.ros._debian import DEBIAN_DIST, ROS_MODULES, _RosFinder

    f = _RosFinder([DEBIAN_DIST])
    assert f.find_spec("rospy") is not None and f.find_spec("genpy") is not None
    assert f.find_spec("apt") is None  # in Debian's dist-packages, but not a ROS module
    assert "apt" not in ROS_MODULES and importlib.util.find_spec("apt") is None


def test_messages_are_fig_4_12(_ros1):
    from rosfuse_msgs.msg import Control, Peripheral

    for cls, name in ((Peripheral, "rosfuse_msgs/Peripheral"), (Control, "rosfuse_msgs/Control")):
        assert cls._type == name and cls.__slots__ == FIG_4_12 and cls._slot_types == TYPES_4_12
    from std_msgs.msg import Header

    assert type(Peripheral().header) is Header  # the installed std_msgs, not a copy
    share = _ros1 / "share" / "rosfuse_msgs"
    shipped = SRC / "vaplan" / "ros" / "share" / "rosfuse_msgs"
    assert (share / "msg" / "Peripheral.msg").read_text() == (shipped / "msg" / "Peripheral.msg").read_text()
    assert (share / "manifest.xml").is_file() and (shipped / "package.xml").is_file()


def test_module_action_expanded_like_genaction():
    from vaplan_msgs.msg import (
        ModuleAction,
        ModuleActionGoal,
        ModuleFeedback,
        ModuleGoal,
        ModuleResult,
    )

    assert ModuleAction.__slots__ == ["action_goal", "action_result", "action_feedback"]
    assert ModuleActionGoal._slot_types == ["std_msgs/Header", "actionlib_msgs/GoalID", "vaplan_msgs/ModuleGoal"]
    assert ModuleGoal.__slots__[:4] == ["task", "node", "subtask", "mode"]
    assert ModuleResult.__slots__[:3] == ["result", "outcome", "cost"] and ModuleFeedback.__slots__[0] == "progress"
    from actionlib_msgs.msg import GoalID

    assert type(ModuleActionGoal().goal_id) is GoalID


_values = st.one_of(st.floats(allow_nan=False, allow_infinity=False, width=32),
                    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=8),
                    st.integers(-(2**31), 2**31 - 1))


@settings(max_examples=80, deadline=None)
@given(st.lists(_values, max_size=12), st.floats(0, 2e9))
def test_message_round_trips_through_the_ros_wire(values, stamp):
    from rosfuse_msgs.msg import Peripheral

    from vaplan.ros.ros1 import from_ros, to_ros

    types = tuple(0 if isinstance(v, float) else 1 if isinstance(v, str) else 2 for v in values)
    m = Message("block_1", types, tuple(v if t == 0 else 0.0 for v, t in zip(values, types, strict=True)),
                tuple(v if t == 1 else "" for v, t in zip(values, types, strict=True)),
                tuple(v if t == 2 else 0 for v, t in zip(values, types, strict=True)), stamp=stamp)
    ros = to_ros(m, Peripheral)
    n = len(values)
    assert len(ros.float_members) == len(ros.string_members) == len(ros.int_members) == ros.number_members == n
    buf = io.BytesIO()
    ros.serialize(buf)
    back = from_ros(Peripheral().deserialize(buf.getvalue()))
    assert back == Message(m.name, types, m.float_members, m.string_members, m.int_members, back.stamp)
    assert back.values() == values  # the float32 members are float32 already
    assert back.data_types == types and back.number_members == n
    assert abs(back.stamp - stamp) < 1e-6 * max(1.0, stamp) + 1e-9
    assert all(np.float32(x) == x for x in back.float_members)


def test_the_4th_member_is_the_4th_element_on_the_ros_wire():
    from rosfuse_msgs.msg import Control

    from vaplan.ros.ros1 import from_ros, to_ros
    from vaplan.rosfuse.protocol import Declaration

    decl = Declaration("led", (0, 1, 0, 2), kind="control")
    ros = to_ros(Message.from_values(decl, [0.5, "on", -2.0, 7]), Control)
    assert list(ros.int_members) == [0, 0, 0, 7] and list(ros.string_members) == ["", "on", "", ""]
    assert list(ros.float_members) == [0.5, 0.0, -2.0, 0.0]
    buf = io.BytesIO()
    ros.serialize(buf)
    raw = buf.getvalue()
    # the serialized int_members array (the last field): uint32 length 4, then 0, 0, 0, 7 (int32 LE)
    assert raw.endswith(b"\x04\x00\x00\x00" + b"\x00" * 12 + b"\x07\x00\x00\x00")
    assert from_ros(Control().deserialize(raw)).values() == [0.5, "on", -2.0, 7]


@pytest.mark.parametrize("arrays, words", [
    ({"int_members": [1]}, "int_members has 1 elements, number_members is 3"),
    ({"int_members": [1, 0, 1], "float_members": [0.0, 2.5, 0.0]}, "float_members[1] is 2.5 but member 1 is int"),
])
def test_from_ros_rejects_arrays_that_do_not_fit(arrays, words):
    from rosfuse_msgs.msg import Control

    from vaplan.ros.ros1 import from_ros

    with pytest.raises(ValueError) as info:
        from_ros(Control(name="relays", number_members=3, data_types=[2, 2, 2], **arrays))
    assert words in str(info.value)


def test_concurrent_generation_is_atomic(tmp_path):
    env_dir = tmp_path / "cache"
    code = "from vaplan.ros.msgs import ros1_messages; print(ros1_messages())"
    env = {"PATH": "/usr/bin:/bin", "VAPLAN_ROS1_MSGS_DIR": str(env_dir), "PYTHONPATH": str(SRC),
           "HOME": str(tmp_path)}
    procs = [subprocess.Popen([PY, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert outs[0][0] == outs[1][0]
    assert [p.name for p in env_dir.iterdir()] == [outs[0][0].strip().rsplit("/", 1)[1]]
