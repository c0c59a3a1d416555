"""The ROSFuse packet protocol: encoding, parsing, framing; hypothesis fuzzing of the Python parser."""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vaplan.rosfuse.protocol import (
    MAX_PACKET,
    Declaration,
    Malformed,
    MalformedPacket,
    Message,
    PacketStream,
    encode,
    escape,
    parse_packet,
    unescape,
)

BLOCK = Declaration("block_1", (2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2))
MIXED = Declaration("mixed", (0, 1, 2, 1))
RELAYS = Declaration("relays", (2, 2, 2))
DECLS = {d.name: d for d in (BLOCK, MIXED, RELAYS)}


def test_figure_4_11_packet():
    m = parse_packet(b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\n", DECLS)
    assert m.name == "block_1" and m.number_members == 14
    # member i at index i of its type's array, zeros in the other arrays (Fig. 4.12, 4.1.10)
    assert m.int_members == (1, 0, 120, 33, 40, 512, 600, 0, 0, 0, 0, 0, 0, 25)
    assert m.float_members == (0, 0, 0, 0, 0, 0, 0, 0.5, -1.25, 90.0, 0.01, 0.02, 9.81, 0)
    assert m.string_members == ("",) * 14
    assert m.values()[7] == 0.5 and m.values()[13] == 25


def test_the_thesis_sentence():
    """"if the 4th member of a packet is an integer, then it will be stored in the 4th element of the
    integer member array" (4.1.10)."""
    decl = Declaration("p", (0, 1, 0, 2, 1))
    m = parse_packet(b"&p,1.5,a,2.5,42,b\n", {"p": decl})
    assert m.int_members[3] == 42 and m.int_members == (0, 0, 0, 42, 0)
    assert m.float_members == (1.5, 0.0, 2.5, 0.0, 0.0) and m.string_members == ("", "a", "", "", "b")
    assert len(m.float_members) == len(m.string_members) == len(m.int_members) == m.number_members == 5


def test_record_names_fields_with_their_units():
    decl = Declaration("block_1", BLOCK.data_types, ("bool", "bool", "range", "range", "range", "adc_raw",
                                                    "adc_raw", "roll", "pitch", "yaw", "accx", "accy", "accz",
                                                    "temperature"))
    m = parse_packet(b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\n", {"block_1": decl},
                     stamp=12.5)
    rec = decl.record(m)
    assert rec["name"] == "block_1" and rec["stamp"] == 12.5
    assert list(rec["fields"]) == list(decl.member_names)
    assert rec["fields"]["range_0"] == {"value": 120, "unit": "range"}
    assert rec["fields"]["pitch"] == {"value": -1.25, "unit": "pitch"}
    assert rec["fields"]["temperature"] == {"value": 25, "unit": "temperature"}
    assert BLOCK.record(parse_packet(b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\n",
                                     DECLS))["fields"]["m13"] == {"value": 25, "unit": None}
    with pytest.raises(ValueError, match="does not match"):
        decl.record(Message.from_values(RELAYS, [1, 2, 3]))


def test_crlf_and_escapes():
    m = parse_packet(b"&mixed,-1.5e2,a\\cb\\ac\\\\d\\n\\r\\t,42,\r\n", DECLS)
    assert m.float_members == (-150.0, 0.0, 0.0, 0.0) and m.int_members == (0, 0, 42, 0)
    assert m.string_members == ("", "a,b&c\\d\n\r\t", "", "")


def test_encode_is_exact():
    assert encode(RELAYS, [1, 0, 1]) == b"&relays,1,0,1\n"
    assert encode(MIXED, [2.5, "a,b&c", -3, ""]) == b"&mixed,2.5,a\\cb\\ac,-3,\n"
    assert encode(MIXED, ["1e-7", "x", "7", "y"]) == b"&mixed,1e-07,x,7,y\n"


@pytest.mark.parametrize(
    "packet, reason",
    [
        (b"&nobody,1,2,3\n", "unknown-label"),
        (b"&relays\n", "field-count"),
        (b"&relays,1,2\n", "field-count"),
        (b"&relays,1,2,3,\n", "field-count"),
        (b"&relays,1,2,1.0\n", "bad-int"),
        (b"&relays,1,,3\n", "bad-int"),
        (b"&relays,1, 2,3\n", "bad-int"),
        (b"&relays,1,2147483648,3\n", "int-range"),
        (b"&relays,1,-2147483649,3\n", "int-range"),
        (b"&mixed,nan,a,1,b\n", "bad-float"),
        (b"&mixed,inf,a,1,b\n", "bad-float"),
        (b"&mixed,1e400,a,1,b\n", "bad-float"),
        (b"&mixed,1e,a,1,b\n", "bad-float"),
        (b"&mixed,1,a\\x,1,b\n", "bad-escape"),
        (b"&mixed,1,a,1,b\\\n", "bad-escape"),
        (b"&mixed,1,\xff,1,b\n", "utf8"),
        (b"&mixed,1,\xed\xa0\x80,1,b\n", "utf8"),
        (b"&mixed,1,a\tb,1,b\n", "control-char"),
        (b"&relays,1,2,3\r\r\n", "control-char"),
        (b"&mixed,1," + b"x" * 250 + b",1,b\n", "overlong"),
    ],
)
def test_malformed_reasons(packet, reason):
    with pytest.raises(MalformedPacket) as info:
        parse_packet(packet, DECLS)
    assert info.value.reason == reason
    s = PacketStream(DECLS.values())
    (ev,) = s.feed(packet)
    assert isinstance(ev, Malformed) and ev.reason == reason and s.malformed == 1


def test_length_limit_is_inclusive():
    head = b"&relays,1,2,"
    body = head + b"0" * (MAX_PACKET - len(head) - 2) + b"7\n"
    assert len(body) == MAX_PACKET
    assert parse_packet(body, DECLS).int_members == (1, 2, 7)
    s = PacketStream(DECLS.values())
    assert s.feed(body)[0].int_members == (1, 2, 7)  # all ints: the int array is the whole packet
    assert s.feed(body[:-1] + b"\r\n")[0].reason == "overlong"


def test_stream_resynchronises():
    s = PacketStream(DECLS.values())
    ev = s.feed(b"noise&relays,1&relays,2,2,2\n" + b"&" + b"y" * 400 + b"\n&relays,3,3,3\n")
    assert [type(e).__name__ for e in ev] == ["Malformed", "Message", "Malformed", "Message"]
    assert [e.reason for e in ev if isinstance(e, Malformed)] == ["truncated", "overlong"]
    assert s.packets == 2 and s.malformed == 2 and s.skipped_bytes == 5 + 400 - (MAX_PACKET - 1) + 1
    s.feed(b"&relays,4")
    assert s.reset()[0].reason == "interrupted" and s.pending == 0


def test_message_layout_checks():
    m = Message.from_values(MIXED, [1, "a", 2, "b"])
    assert Message.from_dict(m.to_dict()) == m
    assert m.to_dict()["float_members"] == [1.0, 0.0, 0.0, 0.0] and m.to_dict()["int_members"] == [0, 0, 2, 0]
    with pytest.raises(ValueError, match="member 2"):
        Message.from_values(MIXED, [1, "a", 2.5, "b"])
    with pytest.raises(ValueError):
        encode(RELAYS, [1, 2])
    with pytest.raises(ValueError):
        escape("bell\x07")


@pytest.mark.parametrize(
    "arrays, words",
    [
        # the layout of each type's members in packet order (not Fig. 4.12's) is refused
        ({"float_members": (1.0,), "int_members": (2,)}, "float_members has 1 elements, number_members is 2"),
        ({"float_members": (1.0, 0.0), "int_members": (2,)}, "int_members has 1 elements"),
        ({"float_members": (1.0, 5.0), "int_members": (0, 2)}, "float_members[1] is 5.0 but member 1 is int"),
        ({"float_members": (1.0, 0.0), "int_members": (3, 2)}, "int_members[0] is 3 but member 0 is float"),
        ({"float_members": (1.0, 0.0), "int_members": (0, 2), "string_members": ("x", "")},
         "string_members[0] is 'x' but member 0 is float"),
        ({"float_members": (1.0, float("nan")), "int_members": (0, 2)}, "float_members[1] is nan"),
    ],
)
def test_arrays_that_break_the_layout_are_refused(arrays, words):
    words = re.escape(words)
    with pytest.raises(ValueError, match=words):
        Message("x", (0, 2), **arrays)
    with pytest.raises(ValueError, match=words):
        Message.from_dict({"name": "x", "data_types": [0, 2], **{k: list(v) for k, v in arrays.items()}})


def test_an_array_of_a_type_no_member_has_may_be_empty():
    m = Message("relays", (2, 2, 2), int_members=(1, 0, 1))
    assert m.float_members == (0.0, 0.0, 0.0) and m.string_members == ("", "", "")
    assert m == Message.from_values(RELAYS, [1, 0, 1])
    with pytest.raises(ValueError, match="float_members has 0 elements"):
        Message("x", (0, 2), int_members=(0, 1))
    with pytest.raises(ValueError, match="number_members is 3 but data_types has 2"):
        Message("x", (2, 2), int_members=(0, 1), number_members=3)
    with pytest.raises(ValueError, match="data_types must be"):
        Message("x", (2, 5), int_members=(0, 1))


# ---- property tests ------------------------------------------------------------------------

def _reference_events(data: bytes, decls) -> list:
    """Byte-at-a-time framing written plainly from the spec (the same loop as the C library)."""
    out, buf, inside = [], bytearray(), False
    for b in data:
        if b == ord("&"):
            if inside:
                out.append(("bad", "truncated"))
            buf, inside = bytearray(b"&"), True
        elif not inside:
            continue
        elif b == ord("\n"):
            inside = False
            try:
                m = parse_packet(bytes(buf[1:]), decls)
                out.append(("ok", m))
            except MalformedPacket as exc:
                out.append(("bad", exc.reason))
        elif len(buf) + 2 > MAX_PACKET:
            inside = False
            out.append(("bad", "overlong"))
        else:
            buf.append(b)
    return out


def _events(evs) -> list:
    return [("bad", e.reason) if isinstance(e, Malformed) else ("ok", e) for e in evs]


packet_bytes = st.lists(
    st.one_of(
        st.binary(max_size=40),
        st.sampled_from([b"&", b"\n", b"\r\n", b",", b"\\", b"&relays,", b"&mixed,", b"&block_1,", b"1", b"-2.5e3",
                         b"\xff", b"\xc3\xa9", b"x" * 300, b"\\c", b"\\a"]),
    ),
    max_size=30,
).map(b"".join)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=packet_bytes, cuts=st.lists(st.integers(0, 2000), max_size=6))
def test_stream_matches_reference_in_any_chunking(data, cuts):
    s = PacketStream(DECLS.values())
    got = []
    prev = 0
    for c in sorted(set(c % (len(data) + 1) for c in cuts)) + [len(data)]:
        got += s.feed(data[prev:c])
        assert s.pending <= MAX_PACKET  # bounded memory
        prev = c
    assert _events(got) == _reference_events(data, DECLS)
    assert s.packets + s.malformed == len(got)


values_for = {
    0: st.floats(allow_nan=False, allow_infinity=False, width=64),
    1: st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters=[chr(c) for c in range(32) if c not in (9, 10, 13)] + ["\x7f"]), max_size=12),
    2: st.integers(-(2**31), 2**31 - 1),
}


@st.composite
def declared_values(draw):
    types = draw(st.lists(st.sampled_from([0, 1, 2]), min_size=1, max_size=8))
    decl = Declaration("dev_" + str(len(types)), tuple(types))
    return decl, [draw(values_for[t]) for t in types]


@settings(max_examples=300, deadline=None)
@given(declared_values())
def test_encode_parse_round_trip(dv):
    decl, values = dv
    try:
        packet = encode(decl, values)
    except ValueError:
        assert sum(len(escape(v)) if isinstance(v, str) else 25 for v in values) > 200
        return
    assert len(packet) <= MAX_PACKET and packet.count(b"&") == 1 and packet.count(b"\n") == 1
    m = parse_packet(packet, {decl.name: decl})
    assert m.values() == values
    # Fig. 4.12, written plainly: member i at index i of the array of its type, 0 / "" / 0 elsewhere
    assert m.float_members == tuple(v if t == 0 else 0.0 for v, t in zip(values, decl.data_types, strict=True))
    assert m.string_members == tuple(v if t == 1 else "" for v, t in zip(values, decl.data_types, strict=True))
    assert m.int_members == tuple(v if t == 2 else 0 for v, t in zip(values, decl.data_types, strict=True))
    assert Message.from_dict(m.to_dict()) == m == Message.from_values(decl, values)


@given(st.text(max_size=30))
def test_unescape_inverts_escape(text):
    try:
        esc = escape(text)
    except ValueError:  # only the control characters other than TAB, CR and LF cannot be carried
        assert any((ord(c) < 0x20 and c not in "\t\r\n") or c == "\x7f" for c in text), repr(text)
    else:
        assert not set(esc) & set(",&\n\r\t")
        assert unescape(esc) == text


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_parse_packet_never_crashes(data):
    try:
        m = parse_packet(data, DECLS)
    except MalformedPacket:
        return
    assert m.name in DECLS
    assert all(math.isfinite(x) for x in m.float_members)


def test_large_random_stream_is_bounded():
    import random

    rng = random.Random(4)
    chunks = [rng.randbytes(rng.randint(0, 2000)) for _ in range(300)]
    chunks += [b"&" + rng.randbytes(5000) for _ in range(50)]  # missing terminators, overlong
    s = PacketStream(DECLS.values())
    for c in chunks:
        s.feed(c)
        assert s.pending <= MAX_PACKET
    assert s.malformed >= 50
