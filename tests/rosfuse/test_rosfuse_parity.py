"""The C library and the Python reference accept and reject exactly the same packets.

Arbitrary byte streams go through ``firmware/build/rosfuse_host parse`` (the C parser) and
:class:`PacketStream`; the event sequences must agree reason for reason and value for value (C
stores floats as 32-bit, so floats agree to float precision, and it rejects floats past FLT_MAX).
"""

from __future__ import annotations

import subprocess

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vaplan.rosfuse.protocol import FLOAT, INT, Declaration, Malformed, PacketStream

DECLS = [
    Declaration("block_1", (2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2)),
    Declaration("mixed", (0, 1, 2, 1)),
    Declaration("relays", (2, 2, 2)),
]
ARGS = [f"{d.name}:{''.join(map(str, d.data_types))}" for d in DECLS]
FLT_MAX = 3.4028234663852886e38


def c_events(host, data: bytes) -> tuple[list, str]:
    out = subprocess.run([str(host), "parse", *ARGS], input=data, capture_output=True, check=True).stdout
    lines = out.decode().splitlines()
    return lines[:-1], lines[-1]


def agree(c_line: str, ev, stream) -> bool:
    if isinstance(ev, Malformed):
        return c_line == f"bad {ev.reason}"
    vals = ev.values()
    if any(t == FLOAT and abs(v) > FLT_MAX for t, v in zip(ev.data_types, vals, strict=True)):
        return c_line == "bad bad-float"
    parts = c_line.split(" ")
    if parts[:2] != ["ok", ev.name] or len(parts) != 2 + len(vals):
        return False
    for t, v, tok in zip(ev.data_types, vals, parts[2:], strict=True):
        kind, _, text = tok.partition(":")
        if t == INT and (kind != "i" or int(text) != v):
            return False
        if t == FLOAT and (kind != "f" or abs(float(text) - v) > 1e-6 * abs(v) + 1e-37):
            return False
        if t not in (INT, FLOAT) and (kind != "s" or bytes.fromhex(text).decode() != v):
            return False
    return True


streams = st.lists(
    st.one_of(
        st.binary(max_size=30),
        st.sampled_from([b"&", b"\n", b"\r\n", b"\r", b",", b"\\", b"\\c", b"\\a", b"\\n", b"\\q", b"&relays,",
                         b"&mixed,", b"&block_1,", b"&Relays,", b"1", b"-7", b"2147483648", b"+0.5e-3", b".",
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
        assert agree(line, ev, s), (data, line, ev)
    c_malformed = int(end.split("malformed=")[1].split()[0])
    assert c_malformed == s.malformed
    assert end.endswith(f"skipped={s.skipped_bytes}")


def test_known_stream_agrees(rosfuse_host):
    data = (b"zz&relays,1,2,3\n&relays,1\n&mixed,1.5,a\\cb,3,\xc3\xa9\n&mixed,1e400,a,1,b\n"
            b"&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,25\r\n&" + b"q" * 300 + b"\n")
    lines, end = c_events(rosfuse_host, data)
    assert lines == ["ok relays i:1 i:2 i:3", "bad field-count", "ok mixed f:1.5 s:612c62 i:3 s:c3a9",
                     "bad bad-float", lines[4], "bad overlong"]
    assert lines[4].startswith("ok block_1 i:1 i:0 i:120")
    assert end.startswith("end packets=3 malformed=3")
