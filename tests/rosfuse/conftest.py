"""Fixtures of the ROSFuse tests: the host-built C program, pseudo-terminal pairs and the fake
device (``vaplan rosfuse fake-device``) in its own process."""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import tty
from pathlib import Path

import pytest

from support import require

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
HERE = Path(__file__).resolve().parent
EXAMPLE = ROOT / "examples" / "rosfuse" / "sensor_blocks.cfg"
VAPLAN = [sys.executable, "-m", "vaplan"]


@pytest.fixture(scope="session")
def rosfuse_host() -> Path:
    """firmware/build/rosfuse_host, built with make and gcc."""
    require(bool(shutil.which("make") and shutil.which(os.environ.get("CC", "cc"))), "make and a C compiler")
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "host"], check=True, capture_output=True)
    return FIRMWARE / "build" / "rosfuse_host"


class FakeDevice:
    """``vaplan rosfuse fake-device CONFIG ARGS...`` in its own process; ``port`` is the path it
    printed first (its ``--link``, else its pty). :meth:`stop` unplugs it and returns the control
    lines it printed and its counters."""

    def __init__(self, config: Path | str, *args: str, env: dict | None = None):
        self.proc = subprocess.Popen([*VAPLAN, "rosfuse", "fake-device", str(config), *args], env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        first = self.proc.stdout.readline()
        if not first:
            _, err = self.proc.communicate(timeout=30)
            pytest.fail(f"fake-device did not start: {err[-2000:]}")
        self.port = first.strip()
        self.controls: list[dict] = []
        self.summary: dict = {}

    def next_control(self, timeout: float = 30.0) -> dict:
        """The next control the device received (the JSON line it printed), waiting for it."""
        if not select.select([self.proc.stdout], [], [], timeout)[0]:
            pytest.fail(f"the fake device received no control within {timeout:g} s")
        line = json.loads(self.proc.stdout.readline())
        self.controls.append(line)
        return line

    def stop(self, timeout: float = 20.0) -> tuple[list[dict], dict]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        deadline = threading.Timer(timeout, self.proc.kill)
        deadline.start()
        try:  # through the file objects: next_control()'s readline() may hold part of the output
            with self.proc.stdout, self.proc.stderr:
                out, err = self.proc.stdout.read(), self.proc.stderr.read()
            self.proc.wait()
        finally:
            deadline.cancel()
        assert self.proc.returncode == 0, err[-2000:]
        *rest, self.summary = [json.loads(line) for line in out.splitlines()]
        self.controls += rest
        return self.controls, self.summary

    def __enter__(self) -> FakeDevice:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.stop()


class Pty:
    """A raw pseudo-terminal pair: the MCU side is ``master``, the bridge opens ``path``."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture
def pty_pair():
    p = Pty()
    yield p
    p.close()


def write_config(tmp_path: Path, port: str, extra: str = "") -> Path:
    """The Fig. 4.13 example with <COM> pointing at ``port``, plus more sections."""
    text = (HERE / "fig413.cfg").read_text().replace("/dev/ttyACM0", port) + extra
    path = tmp_path / "rosfuse.cfg"
    path.write_text(text)
    return path


BLOCKS_AND_ECHO = """
<PERIP>
  <PERIP_NAME>block_2
  <NUM_READINGS>14
  <DATA_TYPES>2,2,2,2,2,2,2,0,0,0,0,0,0,2
<PERIP>
  <PERIP_NAME>relays_state
  <NUM_READINGS>3
  <DATA_TYPES>2,2,2
<PERIP>
  <PERIP_NAME>lat
  <NUM_READINGS>4
  <DATA_TYPES>2,2,2,1
"""



def _mcu_emulator_module():
    """firmware/tools/mcu_emulator.py (boots the demo firmware in QEMU / simavr), imported by path."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("mcu_emulator", FIRMWARE / "tools" / "mcu_emulator.py")
    mod = sys.modules.setdefault("mcu_emulator", importlib.util.module_from_spec(spec))
    spec.loader.exec_module(mod)
    return mod


mcu_emulator = _mcu_emulator_module()
NEEDS = {"cortex-m4": "arm-none-eabi-gcc and qemu-system-arm (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi "
                      "qemu-system-arm)",
         "atmega2560": "avr-gcc and simavr's library (Debian: gcc-avr avr-libc libsimavr-dev)"}
_built: dict[str, Path] = {}


@pytest.fixture(params=sorted(NEEDS), scope="module")
def mcu_target(request):
    """An emulated MCU target with its demo firmware built (``make -C firmware mcu`` / ``mcu-avr``)."""
    target = mcu_emulator.TARGETS[request.param]
    require(target.available(), NEEDS[target.name])
    if target.name not in _built:
        try:
            _built[target.name] = target.build()
        except subprocess.CalledProcessError as exc:
            pytest.fail(f"make -C firmware {target.make_target} failed:\n{exc.stdout}\n{exc.stderr}")
    return target


@pytest.fixture
def mcu_board(mcu_target):
    """The demo firmware running on the emulated MCU; ``.path`` is its UART's pty."""
    with mcu_emulator.EmulatedMcu(mcu_target) as board:
        yield board
        assert board.alive(), f"the emulator exited during the test: {bytes(board.log)[-2000:]!r}"
