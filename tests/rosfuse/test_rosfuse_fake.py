"""``vaplan rosfuse fake-device``: the configuration's device on a pty, for working without the
hardware; the shipped example configuration and the copy-paste session of docs/rosfuse.md."""

from __future__ import annotations

import json
import os
import shlex
import subprocess

import pytest

from conftest import EXAMPLE, ROOT, VAPLAN, FakeDevice, write_config
from support import wait_until
from vaplan.rosfuse.bridge import Bridge
from vaplan.rosfuse.config import load_config
from vaplan.rosfuse.fake import FakeDevice as InProcessDevice
from vaplan.rosfuse.protocol import Message

DOC = (ROOT / "docs" / "rosfuse.md").read_text()
DOC_LINK = "/tmp/rosfuse-tty"
# the session of docs/rosfuse.md ("Without the hardware"), with {link} for its /tmp/rosfuse-tty
SESSION = {
    "device": "vaplan rosfuse fake-device examples/rosfuse/sensor_blocks.cfg --link {link}",
    "echo": "vaplan rosfuse echo examples/rosfuse/sensor_blocks.cfg --port {link} --count 7",
    "send": "vaplan rosfuse send examples/rosfuse/sensor_blocks.cfg --port {link} --control relays 1 0 1",
}


def expected(decl, index: int, rnd: int) -> list:
    """The fake device's values, written plainly from its docstring."""
    out = []
    for k, t in enumerate(decl.data_types):
        unit = decl.units[k] if decl.units else ""
        if t == 2:
            out.append((7 * rnd + 13 * k + index) % (2 if unit == "bool" else 1024))
        elif t == 0:
            out.append(round((rnd % 1000) * 0.01 - k, 2))
        else:
            out.append(f"r{rnd}")
    return out


def run(cmd: str, link) -> subprocess.CompletedProcess:
    argv = shlex.split(cmd.format(link=link))
    assert argv[0] == "vaplan"
    return subprocess.run([*VAPLAN, *argv[1:]], cwd=ROOT, capture_output=True, text=True, timeout=60)


def test_the_documented_session(tmp_path):
    for cmd in SESSION.values():
        assert cmd.format(link=DOC_LINK) in DOC, cmd
    cfg = load_config(EXAMPLE)
    link = tmp_path / "rosfuse-tty"
    argv = shlex.split(SESSION["device"].format(link=link))
    with FakeDevice(ROOT / argv[3], *argv[4:]) as device:
        assert device.port == str(link) and os.readlink(link).startswith("/dev/pts/")
        echo = run(SESSION["echo"], link)
        assert echo.returncode == 0, echo.stderr
        *records, last = [json.loads(line) for line in echo.stdout.splitlines()]
        assert last["packets"] >= 7 and last["malformed"] == 0  # a poll may read past the 7th
        assert len(records) == 7 and {r["name"] for r in records} == {d.name for d in cfg.peripherals}
        for r in records:  # every field named, with its unit, from the configuration
            decl = cfg.peripheral(r["name"])
            assert list(r["fields"]) == list(decl.names)
            assert [f["unit"] for f in r["fields"].values()] == list(decl.units)
            values = [f["value"] for f in r["fields"].values()]
            index = [d.name for d in cfg.peripherals].index(r["name"])
            assert any(values == expected(decl, index, rnd) for rnd in range(10_000)), (r["name"], values)
        block = next(r for r in records if r["name"] == "block_1")["fields"]
        assert block["range_1"]["unit"] == "cm" and block["temperature"]["unit"] == "degC"
        sent = run(SESSION["send"], link)
        assert sent.returncode == 0, sent.stderr
        got = device.next_control()
        assert got["name"] == "relays" and got == json.loads(sent.stdout) | {"stamp": got["stamp"]}
        assert [f["value"] for f in got["fields"].values()] == [1, 0, 1]
    assert not link.is_symlink()  # the device is unplugged: its link is gone
    assert device.summary["controls"] == 1 and device.summary["malformed"] == 0
    assert device.summary["sent"] >= 7


def test_a_control_is_answered_with_its_state_peripheral(tmp_path):
    cfg = load_config(EXAMPLE)
    with InProcessDevice(cfg) as device, Bridge(cfg, port=device.path) as bridge:
        bridge.open()
        bridge.send("relays", [1, 0, 1])
        wait_until(lambda: device.receive(0.1), timeout=10, what="the control")
        state = Message.from_values(cfg.peripheral("relays_state"), [1, 0, 1])
        got: list[Message] = []
        wait_until(lambda: got.extend(bridge.poll()) or any(m.name == "relays_state" for m in got), timeout=10,
                   what="relays_state")
        assert [m.values() for m in got if m.name == "relays_state"] == [state.values()]
        assert device.stats().controls == 1 and device.stats().malformed == 0


def test_nothing_is_buffered_while_nobody_listens(tmp_path):
    cfg = load_config(write_config(tmp_path, "/dev/null-not-used"))
    with InProcessDevice(cfg) as device:
        for _ in range(50):
            device.play_round()
        assert not device.listening() and device.stats().sent == 0 and device.stats().dropped == 50
        with Bridge(cfg, port=device.path) as bridge:
            bridge.open()
            assert device.listening()
            device.play_round()
            got: list[Message] = []
            wait_until(lambda: got.extend(bridge.poll()) or got, timeout=10, what="a packet")
            decl = cfg.peripheral("block_1")
            assert [m.values() for m in got] == [expected(decl, 0, 50)]  # round 50, nothing older
        assert device.stats().sent == 1


def test_layout_of_every_type_through_the_bridge(tmp_path):
    cfg = load_config(EXAMPLE)
    with InProcessDevice(cfg) as device, Bridge(cfg, port=device.path) as bridge:
        bridge.open()
        device.play_round()
        got: list[Message] = []
        wait_until(lambda: got.extend(bridge.poll()) or any(m.name == "status" for m in got), timeout=10,
                   what="status")
        status = next(m for m in got if m.name == "status")  # types 1, 0, 2
        assert status.string_members == ("r0", "", "") and status.float_members == (0.0, -1.0, 0.0)
        assert status.int_members == (0, 0, (13 * 2 + 5) % 1024)


def test_link_is_refused_over_a_file_and_replaces_a_stale_link(tmp_path):
    cfg = write_config(tmp_path, "/dev/null-not-used")
    taken = tmp_path / "taken"
    taken.write_text("keep")
    res = subprocess.run([*VAPLAN, "rosfuse", "fake-device", str(cfg), "--link", str(taken)], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "--link" in res.stderr and "exists" in res.stderr
    assert taken.read_text() == "keep"
    stale = tmp_path / "stale"
    os.symlink("/dev/pts/999999", stale)  # left by a device that was killed
    with FakeDevice(cfg, "--link", str(stale)) as device:
        assert device.port == str(stale) and os.readlink(stale).startswith("/dev/pts/")
        assert os.path.exists(stale)
    assert not stale.is_symlink()


@pytest.mark.parametrize("args, words", [(["--rate", "0"], "--rate: the rate must be a number in (0, 10000]"),
                                         (["--rate", "nan"], "--rate: the rate must be a number in (0, 10000]"),
                                         (["--count", "0"], "--count: must be an integer >= 1, got 0")])
def test_bad_options_are_one_line(tmp_path, args, words):
    cfg = write_config(tmp_path, "/dev/null-not-used")
    res = subprocess.run([*VAPLAN, "rosfuse", "fake-device", str(cfg), *args], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and words in res.stderr, res.stderr
