"""Fixtures of the ROSFuse tests: the host-built C program and pseudo-terminal pairs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tty
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
HERE = Path(__file__).resolve().parent


def _need(what: str) -> None:
    if os.environ.get("VAPLAN_REQUIRE_SERVICES"):
        pytest.fail(f"{what} is required in CI")
    pytest.skip(f"{what} not available")


@pytest.fixture(scope="session")
def rosfuse_host() -> Path:
    """firmware/build/rosfuse_host, built with make and gcc."""
    if not shutil.which("make") or not shutil.which(os.environ.get("CC", "cc")):
        _need("make and a C compiler")
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "host"], check=True, capture_output=True)
    return FIRMWARE / "build" / "rosfuse_host"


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
    if not target.available():
        _need(NEEDS[target.name])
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
