"""The ROSFuse packet protocol: encoding, parsing, framing; hypothesis fuzzing of the Python parser."""

from __future__ import annotations

import math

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
    assert m.int_members == (1, 0, 120, 33, 40, 512, 600, 25)
    assert m.float_members == (0.5, -1.25, 90.0, 0.01, 0.02, 9.81)
    assert m.to_json() == {"name": "block_1", "floats": list(m.float_members), "strings": [],
                           "ints": list(m.int_members)}
    assert m.values()[7] == 0.5 and m.values()[13] == 25


def test_crlf_and_escapes():
    m = parse_packet(b"&mixed,-1.5e2,a\\cb\\ac\\\\d\\n\\r\\t,42,\r\n", DECLS)
    assert m.float_members == (-150.0,) and m.int_members == (42,)
    assert m.string_members == ("a,b&c\\d\n\r\t", "")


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
    assert s.feed(body)[0].int_members == (1, 2, 7)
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
    with pytest.raises(ValueError):
        Message("x", (0, 2), float_members=(1.0,))
    m = Message.from_values(MIXED, [1, "a", 2, "b"])
    assert Message.from_dict(m.to_dict()) == m
    with pytest.raises(ValueError, match="member 2"):
        Message.from_values(MIXED, [1, "a", 2.5, "b"])
    with pytest.raises(ValueError):
        encode(RELAYS, [1, 2])
    with pytest.raises(ValueError):
        escape("bell\x07")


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


@given(st.text(max_size=30))
def test_unescape_inverts_escape(text):
    try:
        esc = escape(text)
    except ValueError:
        return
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


def test_large_random_stream_is_bounded_and_fast():
    import random
    import time

    rng = random.Random(4)
    chunks = [rng.randbytes(rng.randint(0, 2000)) for _ in range(300)]
    chunks += [b"&" + rng.randbytes(5000) for _ in range(50)]  # missing terminators, overlong
    s = PacketStream(DECLS.values())
    t = time.perf_counter()
    for c in chunks:
        s.feed(c)
        assert s.pending <= MAX_PACKET
    assert time.perf_counter() - t < 5.0
