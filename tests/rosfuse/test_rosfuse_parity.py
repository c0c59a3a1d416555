"""The C library and the Python reference accept and reject exactly the same packets.

Arbitrary byte streams go through ``firmware/build/rosfuse_host parse`` (the C parser) and
:class:`PacketStream`; the event sequences must agree reason for reason, and for each valid packet
the C message struct's three arrays must equal the Python message's index for index (the Fig. 4.12
layout: member i at index i of its type's array, 0 / "" in the others). C stores floats as 32-bit,
so floats agree to float precision, and it rejects floats past FLT_MAX.
"""

from __future__ import annotations

import subprocess

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vaplan.rosfuse.protocol import FLOAT, Declaration, Malformed, PacketStream, encode

DECLS = [
    Declaration("block_1", (2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2)),
    Declaration("mixed", (0, 1, 2, 1)),
    Declaration("relays", (2, 2, 2)),
    Declaration("wide", (2, 2, 1) + (0,) * 8 + (1, 2, 1)),  # strings past position 8 too
]
ARGS = [f"{d.name}:{''.join(map(str, d.data_types))}" for d in DECLS]
FLT_MAX = 3.4028234663852886e38


def c_events(host, data: bytes) -> tuple[list, str]:
    out = subprocess.run([str(host), "parse", *ARGS], input=data, capture_output=True, check=True).stdout
    lines = out.decode().splitlines()
    return lines[:-1], lines[-1]


def c_arrays(c_line: str) -> tuple[str, list[float], list[str], list[int]]:
    """The name and the three arrays of an ``ok`` line of ``rosfuse_host parse``."""
    _ok, name, f, s, i = c_line.split(" ")
    assert f.startswith("f=") and s.startswith("s=") and i.startswith("i="), c_line
    return (name, [float(x) for x in f[2:].split(",")], [bytes.fromhex(x).decode() for x in s[2:].split(",")],
            [int(x) for x in i[2:].split(",")])


def agree(c_line: str, ev) -> bool:
    """The C event equals the Python one: the same reason, or the same Fig. 4.12 arrays (the C
    struct's own ``float_members``, ``string_members``, ``int_members``, index for index)."""
    if isinstance(ev, Malformed):
        return c_line == f"bad {ev.reason}"
    if any(t == FLOAT and abs(v) > FLT_MAX for t, v in zip(ev.data_types, ev.values(), strict=True)):
        return c_line == "bad bad-float"
    if not c_line.startswith("ok "):
        return False
    name, floats, strings, ints = c_arrays(c_line)
    n = ev.number_members
    if name != ev.name or not len(floats) == len(strings) == len(ints) == n:
        return False
    close = all(abs(c - p) <= 1e-6 * abs(p) + 1e-37 for c, p in zip(floats, ev.float_members, strict=True))
    return close and strings == list(ev.string_members) and ints == list(ev.int_members)


streams = st.lists(
    st.one_of(
        st.binary(max_size=30),
        st.sampled_from([b"&", b"\n", b"\r\n", b"\r", b",", b"\\", b"\\c", b"\\a", b"\\n", b"\\q", b"&relays,",
                         b"&mixed,", b"&block_1,", b"&wide,", b"&Relays,", b"1", b"-7", b"2147483648", b"+0.5e-3", b".",
                         b"1e40", b"\xff", b"\xc3\xa9", b"\xed\xa0\x80", b"\xf0\x9f\xa4\x96", b"x" * 120,
                         b"\x00", b"\x7f"]),
    ),
    max_size=40,
).map(b"".join)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=streams)
def test_c_and_python_parsers_agree(rosfuse_host, data):
    lines, end = c_events(rosfuse_host, data)
    s = PacketStream(DECLS)
    events = s.feed(data)
    assert len(lines) == len(events), (data, lines, events)
    for line, ev in zip(lines, events, strict=True):
        assert agree(line, ev), (data, line, ev)
    c_malformed = int(end.split("malformed=")[1].split()[0])
    assert c_malformed == s.malformed
    assert end.endswith(f"skipped={s.skipped_bytes}")


def test_known_stream_agrees(rosfuse_host):
    data = (b"zz&relays,1,2,3\n&relays,1\n&mixed,1.5,a\\cb,3,\xc3\xa9\n&mixed,1e400,a,1,b\n"
            b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\r\n&" + b"q" * 300 + b"\n")
    lines, end = c_events(rosfuse_host, data)
    assert lines == ["ok relays f=0,0,0 s=,, i=1,2,3", "bad field-count",
                     "ok mixed f=1.5,0,0,0 s=,612c62,,c3a9 i=0,0,3,0", "bad bad-float", lines[4], "bad overlong"]
    assert lines[4] == ("ok block_1 f=0,0,0,0,0,0,0,0.5,-1.25,90,0.00999999978,0.0199999996,9.81000042,0"
                        " s=,,,,,,,,,,,,, i=1,0,120,33,40,512,600,0,0,0,0,0,0,25")
    assert end.startswith("end packets=3 malformed=3")
    s = PacketStream(DECLS)
    events = s.feed(data)
    assert all(agree(line, ev) for line, ev in zip(lines, events, strict=True))


_member = {
    0: st.floats(-1e30, 1e30, width=64).map(lambda x: float(f"{x:.7g}")),  # what a float32 carries
    1: st.text(st.characters(blacklist_categories=("Cs", "Cc"), max_codepoint=0x7FF), max_size=4),
    2: st.integers(-(2**31), 2**31 - 1),
}


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_valid_packets_land_at_the_same_index_in_c_and_python(rosfuse_host, data):
    packets = []
    for decl in DECLS:
        values = [data.draw(_member[t]) for t in decl.data_types]
        packets.append(encode(decl, values))
    lines, end = c_events(rosfuse_host, b"".join(packets))
    events = PacketStream(DECLS).feed(b"".join(packets))
    assert len(lines) == len(events) == len(DECLS) and end.startswith(f"end packets={len(DECLS)} malformed=0")
    for line, ev, decl in zip(lines, events, DECLS, strict=True):
        assert agree(line, ev), (line, ev)
        name, floats, strings, ints = c_arrays(line)
        for i, t in enumerate(decl.data_types):  # and each array is zero / empty away from its type
            assert (floats[i] == 0.0 or t == FLOAT) and (strings[i] == "" or t == 1) and (ints[i] == 0 or t == 2)
