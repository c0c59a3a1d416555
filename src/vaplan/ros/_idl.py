"""IDL types of the ROS 2 messages on the DDS wire (imported only when cyclonedds is installed).

No ``from __future__ import annotations`` here: cyclonedds reads the field annotations as types.
"""

import struct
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


def _string(out: bytearray, s: str) -> None:
    out.extend(b"\x00" * (-len(out) % 4))
    b = s.encode()
    out.extend(struct.pack("<I", len(b) + 1))
    out.extend(b)
    out.append(0)


def _encode_peripheral(m) -> bytes:
    """XCDR1 little-endian bytes of a Fig. 4.12 message, with ``struct`` (several times faster than
    cyclonedds' generic serializer; the tests check both give the same bytes)."""
    out = bytearray(struct.pack("<iI", m.header.stamp.sec, m.header.stamp.nanosec))
    _string(out, m.header.frame_id)
    _string(out, m.name)
    out.extend(b"\x00" * (-len(out) % 4))
    n, f = len(m.data_types), len(m.float_members)
    out.extend(struct.pack(f"<iI{n}iI{f}f", m.number_members, n, *m.data_types, f, *m.float_members))
    out.extend(struct.pack("<I", len(m.string_members)))
    for x in m.string_members:
        _string(out, x)
    out.extend(b"\x00" * (-len(out) % 4))
    k = len(m.int_members)
    out.extend(struct.pack(f"<I{k}i", k, *m.int_members))
    return b"\x00\x01\x00\x00" + bytes(out)


def _read_string(data: bytes, pos: int) -> tuple[str, int]:
    pos += -pos % 4
    (n,) = struct.unpack_from("<I", data, pos)
    return data[pos + 4:pos + 3 + n].decode(), pos + 4 + n


def _decode_peripheral(cls, data: bytes):
    """The inverse of :func:`_encode_peripheral` (``data`` with its 4-byte encapsulation header)."""
    body = memoryview(data)[4:].tobytes()
    sec, nsec = struct.unpack_from("<iI", body, 0)
    frame, pos = _read_string(body, 8)
    name, pos = _read_string(body, pos)
    pos += -pos % 4
    number, n = struct.unpack_from("<iI", body, pos)
    pos += 8
    types = list(struct.unpack_from(f"<{n}i", body, pos))
    pos += 4 * n
    (f,) = struct.unpack_from("<I", body, pos)
    floats = list(struct.unpack_from(f"<{f}f", body, pos + 4))
    pos += 4 + 4 * f
    (k,) = struct.unpack_from("<I", body, pos)
    pos += 4
    strings = []
    for _ in range(k):
        x, pos = _read_string(body, pos)
        strings.append(x)
    pos += -pos % 4
    (k,) = struct.unpack_from("<I", body, pos)
    ints = list(struct.unpack_from(f"<{k}i", body, pos + 4))
    return cls(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame), name=name,
               number_members=number, data_types=types, float_members=floats, string_members=strings,
               int_members=ints)


def _deserialize(cls, data: bytes, has_header: bool = True, use_version_2=None):
    if has_header and not use_version_2 and data[:2] == b"\x00\x01":
        return _decode_peripheral(cls, data)
    return IdlStruct.deserialize.__func__(cls, data, has_header=has_header, use_version_2=use_version_2)


def _serialize(self, buffer=None, endianness=None, use_version_2=None) -> bytes:
    if buffer is None and endianness is None and not use_version_2:
        return _encode_peripheral(self)
    return IdlStruct.serialize(self, buffer=buffer, endianness=endianness, use_version_2=use_version_2)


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


# set after the classes are built: a base class would become part of the XTypes type description
for _cls in (Peripheral, Control):
    _cls.serialize = _serialize
    _cls.deserialize = classmethod(_deserialize)
