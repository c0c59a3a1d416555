"""End to end against the ROSFuse firmware on an emulated MCU: the C library and the demo program
cross-compiled for the Cortex-M4F (``make -C firmware mcu``, booted in qemu-system-arm, mps2-an386)
and for the ATmega2560 (``make -C firmware mcu-avr``, run in simavr), each with its UART on a
pseudo-terminal and its controls parsed in the UART receive interrupt. The host side is the same as
in test_rosfuse_e2e.py: ``vaplan rosfuse echo``/``send`` and :class:`vaplan.rosfuse.bridge.Bridge`."""

from __future__ import annotations

import json
import os
import random
import subprocess
import tty

import pytest
from test_rosfuse_e2e import VAPLAN, poll_until

from conftest import NEEDS, mcu_emulator
from support import require
from vaplan.rosfuse.bridge import Bridge
from vaplan.rosfuse.config import load_config
from vaplan.rosfuse.protocol import Declaration, PacketStream

MCU_CONTROLS = [Declaration("relays", (2, 2, 2)), Declaration("rate", (2,)), Declaration("bench", (2,))]


def demo_config(tmp_path, port: str):
    path = tmp_path / "mcu.cfg"
    path.write_text(f"<SERIAL>\n<COM>{port}\n<BAUD>115200\n" + mcu_emulator.DEMO_SECTIONS)
    return path


def stats(msg) -> dict:
    return dict(zip(mcu_emulator.STATS_FIELDS, msg.int_members, strict=True))


def check_block(name: str, values) -> int:
    """Every value of a block packet (in packet order) is the demo's reading for its round; returns
    the round."""
    b, rnd = int(name.removeprefix("block_")) - 1, values[13]
    assert list(values[:7]) == [mcu_emulator.reading(b, k, rnd) for k in range(7)], (name, values)
    want = [mcu_emulator.reading(b, k, rnd) for k in range(7, 13)]
    assert list(values[7:13]) == pytest.approx(want, rel=1e-6, abs=1e-9), (name, rnd, values)
    return rnd


def echoed(record: dict) -> list:
    """The values of an ``echo`` line in packet order."""
    return [f["value"] for f in record["fields"].values()]


def send_cli(cfg, name: str, *values) -> None:
    res = subprocess.run([*VAPLAN, "rosfuse", "send", str(cfg), "--control", name, *map(str, values)],
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 0, res.stderr


def latest(got, name):
    return [m for m in got if m.name == name][-1]


def test_echo_receives_the_demo_packets_with_their_values(mcu_board, tmp_path):
    cfg = demo_config(tmp_path, mcu_board.path)
    res = subprocess.run([*VAPLAN, "rosfuse", "echo", str(cfg), "--count", "60"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    *packets, last = [json.loads(line) for line in res.stdout.splitlines()]
    assert len(packets) == 60 and last["packets"] >= 60 and last["malformed"] == 0  # a poll may read past 60
    blocks = [p for p in packets if p["name"].startswith("block_")]
    assert {p["name"] for p in blocks} == {"block_1", "block_2"} and len(blocks) >= 50
    rounds = {name: [check_block(name, echoed(p)) for p in blocks if p["name"] == name]
              for name in ("block_1", "block_2")}
    for r in rounds.values():  # nothing lost or reordered between the emulated UART and the host
        assert r == list(range(r[0], r[0] + len(r)))
    mcu = [p for p in packets if p["name"] == "mcu_stats"]
    assert mcu and all(echoed(p)[3] == 0 and echoed(p)[6] == 10 for p in mcu)  # no malformed, 10 ms


def test_controls_from_vaplan_send_change_the_mcu_state(mcu_board, tmp_path):
    cfg_path = demo_config(tmp_path, mcu_board.path)
    with Bridge(load_config(cfg_path)) as bridge:
        bridge.open()
        poll_until(bridge, lambda g: any(m.name == "mcu_stats" for m in g), timeout=20)
        for i, values in enumerate(([1, 0, 7], [2147483647, -2147483648, 0])):
            if i == 0:
                send_cli(cfg_path, "relays", *values)  # another process writes to the port
            else:
                bridge.send("relays", values)
            got = poll_until(bridge, lambda g: any(m.name == "relays_state" for m in g), timeout=20)
            assert [m.int_members for m in got if m.name == "relays_state"] == [tuple(values)]
        # a second control: the round period, echoed in mcu_stats and visible in the round rate
        bridge.send("rate", [50])
        got = poll_until(bridge, lambda g: sum(m.name == "mcu_stats" and m.int_members[6] == 50 for m in g) >= 3,
                         timeout=30)
        s = [stats(m) for m in got if m.name == "mcu_stats" and m.int_members[6] == 50]
        assert s[-1]["controls"] == 3 and s[-1]["malformed"] == 0
        per_s = (s[-1]["round"] - s[1]["round"]) / (s[-1]["uptime_ms"] - s[1]["uptime_ms"]) * 1000
        assert per_s == pytest.approx(20.0, rel=0.1)  # MCU time: 1000 / 50 ms rounds per second
    assert mcu_board.alive()


def malformed_stream(seed: int) -> bytes:
    rnd = random.Random(seed)
    pieces = [b"&relays,1,2\n", b"&relays,1,2,x\n", b"&" + b"9" * 400 + b"\n", b"&relays,1,&", b"&rate,99999999999\n",
              b"&relays,\xff,1,1\n", b"&nobody,1\n", b"&relays,1,2,3\r\r\n", b"\x00\x7f&&&\n\n", b"&relays,1,\x002,3\n",
              b"&bench,1.5\n", b"&relays_state,1,2,3\n"]
    pieces += [rnd.randbytes(rnd.randrange(1, 300)) for _ in range(6)]
    rnd.shuffle(pieces)
    return b"".join(pieces)


def test_malformed_bytes_do_not_wedge_the_mcu(mcu_board, tmp_path):
    cfg_path = demo_config(tmp_path, mcu_board.path)
    stream = malformed_stream({"cortex-m4": 1, "atmega2560": 2}[mcu_board.target.name]) + b"&relays,5,6,7\n"
    ref = PacketStream(MCU_CONTROLS)
    events = ref.feed(stream)
    valid = [e for e in events if hasattr(e, "int_members")]
    assert [(e.name, e.int_members) for e in valid] == [("relays", (5, 6, 7))]
    with Bridge(load_config(cfg_path)) as bridge:
        bridge.open()
        got = poll_until(bridge, lambda g: any(m.name == "mcu_stats" for m in g), timeout=20)
        before = stats(latest(got, "mcu_stats"))
        fd = os.open(mcu_board.path, os.O_RDWR | os.O_NOCTTY)
        try:
            tty.setraw(fd)
            os.write(fd, stream)
        finally:
            os.close(fd)
        got = poll_until(bridge, lambda g: any(m.name == "relays_state" for m in g), timeout=30)
        assert latest(got, "relays_state").int_members == (5, 6, 7)
        got += poll_until(bridge, lambda g: sum(m.name == "mcu_stats" for m in g) >= 2, timeout=20)
        after = stats(latest(got, "mcu_stats"))
        # the MCU parser counted exactly what the Python reference counts in the same bytes
        assert after["malformed"] - before["malformed"] == ref.malformed > 10
        assert after["skipped_bytes"] - before["skipped_bytes"] == ref.skipped_bytes
        assert after["packets"] - before["packets"] == 1 and after["controls"] - before["controls"] == 1
        assert after["round"] > before["round"]  # still streaming its sensor blocks
        blocks = [m for m in got if m.name == "block_1"]
        check_block("block_1", blocks[-1].values())
        # the Fig. 4.12 arrays: member k at index k of its type's array, 0 in the other
        assert blocks[-1].int_members[7:13] == (0,) * 6 and blocks[-1].float_members[:7] == (0.0,) * 7
    assert mcu_board.alive()


def test_bench_counts_instructions_or_cycles_per_packet(mcu_board, tmp_path):
    cfg_path = demo_config(tmp_path, mcu_board.path)
    per = {}
    with Bridge(load_config(cfg_path)) as bridge:
        bridge.open()
        poll_until(bridge, lambda g: any(m.name == "mcu_stats" for m in g), timeout=20)
        for n in (25, 100):
            bridge.send("bench", [n])
            got = poll_until(bridge, lambda g: any(m.name == "bench_result" for m in g), timeout=30)
            done, fmt, parse, hz, length = latest(got, "bench_result").int_members
            assert done == n and 60 <= length <= 120  # every parse of the formatted block_1 succeeded
            k = mcu_board.target.per_tick(hz)
            per[n] = (fmt * k / n, parse * k / n)
    for k in (0, 1):  # the per-packet count does not depend on how many were timed
        assert per[100][k] == pytest.approx(per[25][k], rel=0.05)
        assert 100 < per[100][k] < 200_000


def test_the_unit_tests_pass_on_the_cortex_m4():
    """The host unit tests (tests/test_rosfuse.c) cross-compiled and run on the emulated Cortex-M4F:
    32-bit ints and pointers, single-precision FPU with software double, newlib."""
    require(mcu_emulator.CORTEX_M4.available(), NEEDS["cortex-m4"])
    res = mcu_emulator.run_unit_tests()
    last = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else ""
    assert last.startswith("firmware: ") and last.endswith(" passed, 0 failed"), res.stdout[-3000:] + res.stderr
    assert int(last.split()[1]) > 200 and res.returncode == 0


@pytest.mark.parametrize("budget, words", [("MCU_RAM_BUDGET=4096", "over the budget of 4096"),
                                           ("MCU_FRAME_BUDGET=64", "stack usage")])
def test_make_mcu_fails_past_a_ram_budget(tmp_path, budget, words):
    require(mcu_emulator.CORTEX_M4.available(), NEEDS["cortex-m4"])
    res = subprocess.run(["make", "-s", "-C", str(mcu_emulator.FIRMWARE), "mcu", f"BUILD={tmp_path}", budget],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and words in res.stdout + res.stderr, res.stdout + res.stderr


@pytest.mark.slow
def test_make_qemu_test_runs_from_any_directory(tmp_path):
    """``make -C firmware qemu-test`` (documented in docs/rosfuse.md) finds the interpreter, the tests
    and this tree's code wherever make is started; here it runs one test of this file."""
    require(mcu_emulator.CORTEX_M4.available(), NEEDS["cortex-m4"])
    res = subprocess.run(["make", "-s", "-C", str(mcu_emulator.FIRMWARE), "qemu-test",
                          "QEMU_TEST_ARGS=-p no:cacheprovider -k test_the_unit_tests_pass_on_the_cortex_m4"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "1 passed" in res.stdout
