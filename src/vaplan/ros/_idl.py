"""IDL types of the ROS 2 messages on the DDS wire (imported only when cyclonedds is installed).

No ``from __future__ import annotations`` here: cyclonedds reads the field annotations as types.
"""

from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float32, int32, sequence, uint32

__all__ = ["Time", "Header", "Peripheral", "Control"]


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class Peripheral(IdlStruct, typename="rosfuse_msgs::msg::dds_::Peripheral_"):
    header: Header = field(default_factory=Header)
    name: str = ""
    number_members: int32 = 0
    data_types: sequence[int32] = field(default_factory=list)
    float_members: sequence[float32] = field(default_factory=list)
    string_members: sequence[str] = field(default_factory=list)
    int_members: sequence[int32] = field(default_factory=list)


@dataclass
class Control(IdlStruct, typename="rosfuse_msgs::msg::dds_::Control_"):
    header: Header = field(default_factory=Header)
    name: str = ""
    number_members: int32 = 0
    data_types: sequence[int32] = field(default_factory=list)
    float_members: sequence[float32] = field(default_factory=list)
    string_members: sequence[str] = field(default_factory=list)
    int_members: sequence[int32] = field(default_factory=list)
