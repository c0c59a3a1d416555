"""End to end over a real pseudo-terminal: the host-built C library plays the MCU, the Python bridge
(pyserial) and the ``vaplan rosfuse`` CLI are the host."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import BLOCKS_AND_ECHO, Pty, write_config
from support import wait_until
from vaplan.rosfuse.bridge import Bridge, LinkError
from vaplan.rosfuse.bus import LocalBus, control_topic
from vaplan.rosfuse.config import load_config
from vaplan.rosfuse.protocol import Message

VAPLAN = [sys.executable, "-c", "import sys; from vaplan.cli import main; sys.exit(main(sys.argv[1:]))"]


def start_mcu(host: Path, pty: Pty, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen([str(host), "mcu", "--fd", str(pty.master), *args], pass_fds=[pty.master],
                            stderr=subprocess.PIPE, text=True)
    return proc


def poll_until(bridge: Bridge, cond, timeout: float = 10.0) -> list[Message]:
    got: list[Message] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond(got):
        got += bridge.poll()
    return got


def test_peripherals_and_controls_round_trip(rosfuse_host, pty_pair, tmp_path):
    cfg = load_config(write_config(tmp_path, pty_pair.path, BLOCKS_AND_ECHO))
    bus = LocalBus()
    seen: list[Message] = []
    bus.subscribe("rosfuse/peripheral/**", seen.append)
    with Bridge(cfg, bus=bus) as bridge:
        bridge.open()
        mcu = start_mcu(rosfuse_host, pty_pair, "--blocks", "2", "--rate", "100", "--count", "30", "--linger", "1.5")
        got = poll_until(bridge, lambda g: sum(m.name.startswith("block") for m in g) >= 60)
        blocks = [m for m in got if m.name.startswith("block")]
        assert len(blocks) == 60 and {m.name for m in blocks} == {"block_1", "block_2"}
        first = next(m for m in blocks if m.name == "block_1")
        assert len(first.int_members) == len(first.float_members) == 14  # Fig. 4.12: one per member
        assert first.int_members[0] == 0 and first.float_members[7] == -7.0  # round 0, member 7
        assert first.float_members[:7] == (0.0,) * 7 and first.int_members[7:13] == (0,) * 6
        # host -> MCU: a control published on the bus is written; the MCU answers with relays_state
        bus.publish(control_topic("relays"), Message.from_values(cfg.control("relays"), [1, 0, 7]))
        bridge.send("relays", [0, 1, -5])
        echoed = poll_until(bridge, lambda g: sum(m.name == "relays_state" for m in g) >= 2)
        states = [m.int_members for m in echoed if m.name == "relays_state"]
        assert states == [(1, 0, 7), (0, 1, -5)]
        assert bridge.stats().malformed == 0 and bridge.controls_sent == 2
        assert any(m.name == "relays_state" for m in seen)
        _, err = mcu.communicate(timeout=10)
        assert mcu.returncode == 0
        assert "sent=60 dropped=0 controls=2 malformed=0" in err


def test_unplug_replug_reconnects(rosfuse_host, tmp_path):
    link = tmp_path / "ttyROSFUSE"  # a stable name like /dev/serial/by-id/...
    cfg = load_config(write_config(tmp_path, str(link), BLOCKS_AND_ECHO))
    first = Pty()
    os.symlink(first.path, link)
    bridge = Bridge(cfg, reconnect_s=0.05)
    try:
        bridge.open()
        mcu = start_mcu(rosfuse_host, first, "--blocks", "1", "--rate", "200", "--count", "20", "--linger", "0.1")
        os.close(first.master)  # only the MCU holds the master now
        got = poll_until(bridge, lambda g: len(g) >= 20)
        assert len(got) == 20
        mcu.communicate(timeout=10)  # MCU gone, master closed: the cable is pulled
        os.close(first.slave)
        link.unlink()
        poll_until(bridge, lambda g: not bridge.connected, timeout=5)
        assert not bridge.connected and bridge.disconnects == 1
        with pytest.raises(LinkError):
            bridge.send("relays", [1, 1, 1])
        assert bridge.poll() == []  # device absent: retries quietly
        second = Pty()  # plugged back in, under a new pty, same stable name
        os.symlink(second.path, link)
        poll_until(bridge, lambda g: bridge.connected, timeout=5)
        assert bridge.connected and bridge.reconnects == 1
        mcu2 = start_mcu(rosfuse_host, second, "--blocks", "1", "--rate", "200", "--count", "20", "--linger", "0.1")
        got2 = poll_until(bridge, lambda g: len(g) >= 20)
        assert len(got2) == 20
        mcu2.communicate(timeout=10)
        second.close()
    finally:
        bridge.close()


UNITS = ("bool", "bool", "range", "range", "range", "adc_raw", "adc_raw", "roll", "pitch", "yaw", "accx", "accy",
         "accz", "temperature")
NAMES = ("bool_0", "bool_1", "range_0", "range_1", "range_2", "adc_raw_0", "adc_raw_1", "roll", "pitch", "yaw",
         "accx", "accy", "accz", "temperature")


def test_cli_echo_prints_named_fields_and_stats_on_sigint(rosfuse_host, pty_pair, tmp_path):
    cfg = write_config(tmp_path, "/dev/null-not-used")
    mcu = start_mcu(rosfuse_host, pty_pair, "--blocks", "1", "--rate", "100", "--count", "1000", "--linger", "0")
    echo = subprocess.Popen([*VAPLAN, "rosfuse", "echo", str(cfg), "--port", pty_pair.path],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []

    def printed() -> int:
        if select.select([echo.stdout], [], [], 0.2)[0]:
            lines.append(echo.stdout.readline())
        return len(lines)

    def marker_printed() -> bool:
        printed()
        return json.loads(lines[-1])["fields"]["temperature"]["value"] == 5000

    try:
        wait_until(lambda: printed() >= 5, timeout=20, what="5 packets")
        # a malformed packet in the stream is counted, not printed; the marker packet after it
        # (temperature 5000, which the MCU never sends) shows that echo has read past it
        os.write(pty_pair.master, b"&block_1,x\n&block_1,1,0,120,33,40,512,600,0.5,-1.25,90,0.01,0.02,9.81,5000\n")
        wait_until(marker_printed, timeout=20, what="the marker packet")
        echo.send_signal(signal.SIGINT)
        with echo.stdout, echo.stderr:  # through the file objects: readline() may hold part of it
            out, err = echo.stdout.read(), echo.stderr.read()
        echo.wait(10)
    finally:
        mcu.kill()
        mcu.communicate()
        if echo.poll() is None:
            echo.kill()
    lines += out.splitlines(keepends=True)
    assert echo.returncode == 0, err
    records = [json.loads(x) for x in lines]
    *packets, last = records
    assert len(packets) >= 6
    for p in packets:
        assert set(p) == {"name", "stamp", "fields"} and p["name"] == "block_1" and p["stamp"] > 1e9
        assert list(p["fields"]) == list(NAMES)  # named by the configuration, in packet order
        assert [f["unit"] for f in p["fields"].values()] == list(UNITS)
        values = [f["value"] for f in p["fields"].values()]
        assert all(isinstance(v, int) for v in values[:7] + values[13:])
        assert all(isinstance(v, float) for v in values[7:13])
    assert set(last) == {"packets", "malformed"}
    assert last["packets"] == len(packets) and last["malformed"] >= 1


def test_cli_echo_layout_prints_the_fig_4_12_message(rosfuse_host, pty_pair, tmp_path):
    cfg = write_config(tmp_path, pty_pair.path)
    mcu = start_mcu(rosfuse_host, pty_pair, "--blocks", "1", "--rate", "100", "--count", "300", "--linger", "0")
    try:
        res = subprocess.run([*VAPLAN, "rosfuse", "echo", str(cfg), "--layout", "--count", "2"],
                             capture_output=True, text=True, timeout=60)
    finally:
        mcu.kill()
        mcu.communicate()
    assert res.returncode == 0, res.stderr
    first = json.loads(res.stdout.splitlines()[0])
    assert set(first) == {"stamp", "name", "number_members", "data_types", "float_members", "string_members",
                          "int_members"}
    assert first["number_members"] == 14 and first["string_members"] == [""] * 14
    assert first["int_members"][7:13] == [0] * 6 and first["float_members"][:7] == [0.0] * 7
    assert first["float_members"][13] == 0.0


def test_cli_send_writes_the_control_packet(pty_pair, tmp_path):
    cfg = write_config(tmp_path, pty_pair.path)
    res = subprocess.run([*VAPLAN, "rosfuse", "send", str(cfg), "--control", "relays", "1", "0", "-1"],
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 0, res.stderr
    sent = json.loads(res.stdout)
    assert sent["name"] == "relays" and sent["stamp"] > 1e9
    assert sent["fields"] == {"m0": {"value": 1, "unit": None}, "m1": {"value": 0, "unit": None},
                              "m2": {"value": -1, "unit": None}}
    data = b""
    while select.select([pty_pair.master], [], [], 0.5)[0]:
        data += os.read(pty_pair.master, 1024)
    assert data == b"&relays,1,0,-1\n"


@pytest.mark.parametrize(
    "argv, words",
    [
        (["send", "{cfg}", "--control", "relays", "1", "0"], "--control relays: relays takes 3 values, got 2"),
        (["send", "{cfg}", "--control", "relays", "1", "0", "x"], "--control relays: relays member 2 (int)"),
        (["send", "{cfg}", "--control", "pumps", "1"], "--control: unknown control 'pumps'"),
        (["echo", "{cfg}", "--port", "/nonexistent/tty"], "--port: /nonexistent/tty: cannot open"),
        (["echo", "{bad}"], "line 2: <SERIAL> opens a section"),
    ],
)
def test_cli_errors_are_one_line(tmp_path, argv, words):
    cfg = write_config(tmp_path, "/nonexistent/ttyACM9")
    bad = tmp_path / "bad.cfg"
    bad.write_text("# x\n<SERIAL> oops\n")
    argv = [a.format(cfg=cfg, bad=bad) for a in argv]
    res = subprocess.run([*VAPLAN, "rosfuse", *argv], capture_output=True, text=True, timeout=30)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert words in res.stderr, res.stderr


def test_bridge_thread_run_and_stop(rosfuse_host, pty_pair, tmp_path):
    cfg = load_config(write_config(tmp_path, pty_pair.path))
    with Bridge(cfg) as bridge:
        bridge.open()
        got: list[Message] = []
        stop = threading.Event()
        t = threading.Thread(target=bridge.run, args=(stop, got.append))
        t.start()
        mcu = start_mcu(rosfuse_host, pty_pair, "--blocks", "1", "--rate", "200", "--count", "10", "--linger", "0.1")
        mcu.communicate(timeout=10)
        wait_until(lambda: len(got) >= 10, timeout=10, what="10 packets")
        stop.set()
        t.join(5)
        assert len(got) == 10 and not t.is_alive()
