"""Boot the ROSFuse demo firmware (``make -C firmware mcu``) in qemu-system-arm with its UART on a
pseudo-terminal; used by tests/rosfuse/test_rosfuse_qemu.py and benchmarks/bench_rosfuse.py.

The board is QEMU's ``mps2-an386`` (Cortex-M4F, CMSDK APB UART0 on the pty). QEMU runs with
``-icount shift=0``: virtual time advances 1 ns per guest instruction (and with real time while the
guest sleeps in WFI), so the firmware's SysTick counts guest instructions and the ``bench`` control
reports instruction counts, independent of how fast the host emulates.
"""

from __future__ import annotations

import re
import select
import shutil
import subprocess
import time
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1]
ELF = FIRMWARE / "build" / "cortex-m4" / "rosfuse_demo.elf"
QEMU = "qemu-system-arm"
MACHINE = "mps2-an386"
ICOUNT_SHIFT = 0  # 2**shift ns of virtual time per instruction
PTY_RE = re.compile(rb"char device redirected to (/dev/pts/\d+)")

# The demo's packets, as a Fig. 4.13 configuration (append to a <SERIAL> section).
DEMO_SECTIONS = "".join(
    f"<CONTROL>\n<DEVICE_NAME>{name}\n<NUM_PARAMETERS>{len(types)}\n<DATA_TYPES>{','.join(types)}\n"
    for name, types in (("relays", "222"), ("rate", "2"), ("bench", "2"))
) + "".join(
    f"<PERIP>\n<PERIP_NAME>{name}\n<NUM_READINGS>{len(types)}\n<DATA_TYPES>{','.join(types)}\n"
    for name, types in (("block_1", "22222220000002"), ("block_2", "22222220000002"), ("relays_state", "222"),
                        ("mcu_stats", "22222222"), ("bench_result", "22222"))
)
STATS_FIELDS = ("uptime_ms", "round", "packets", "malformed", "skipped_bytes", "controls", "period_ms",
                "last_error")


def available() -> bool:
    """True when the cross toolchain and QEMU are installed."""
    return all(shutil.which(t) for t in ("make", "arm-none-eabi-gcc", QEMU))


def build() -> Path:
    """``make -C firmware mcu`` (raises CalledProcessError with its output on failure)."""
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "mcu"], check=True, capture_output=True, text=True)
    return ELF


def reading(block: int, member: int, rnd: int):
    """What the demo sends as member ``member`` of ``block_<block+1>`` in round ``rnd``
    (``fill_block`` in firmware/mcu/demo.c): ints for members 0-6 and 13, float32 for 7-12."""
    import numpy as np

    if member == 13:
        return rnd & 0x7FFFFFFF
    if member < 7:
        return (rnd * 7 + member * 13 + block) % 1024
    f = np.float32
    return float(f(rnd % 1000) * f(0.01) - f(member))


class QemuMcu:
    """A running emulated MCU: ``path`` is the pty the host opens (the MCU's UART)."""

    def __init__(self, elf: Path = ELF, timeout: float = 20.0) -> None:
        cmd = [QEMU, "-M", MACHINE, "-nodefaults", "-nic", "none", "-display", "none", "-monitor", "none",
               "-serial", "pty", "-icount", f"shift={ICOUNT_SHIFT},sleep=on", "-kernel", str(elf)]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out = b""
        end = time.monotonic() + timeout
        while (m := PTY_RE.search(out)) is None:
            if self.proc.poll() is not None or time.monotonic() > end:
                self.close()
                raise RuntimeError(f"qemu did not open a pty: {out!r} {self.proc.stderr.read()!r}")
            if select.select([self.proc.stdout], [], [], 0.2)[0]:
                out += self.proc.stdout.read1(4096)
        self.path = m.group(1).decode()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for f in (self.proc.stdout, self.proc.stderr):
            f.close()

    def __enter__(self) -> QemuMcu:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def instructions(ticks: int, tick_hz: int) -> float:
    """Guest instructions in ``ticks`` of the firmware's tick counter under ``-icount``."""
    return ticks * (1e9 / tick_hz) / 2**ICOUNT_SHIFT
