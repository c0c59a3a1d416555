"""Boot the ROSFuse demo firmware (firmware/mcu/demo.c) on an emulated MCU with its UART on a
pseudo-terminal; used by tests/rosfuse/test_rosfuse_qemu.py and benchmarks/bench_rosfuse.py.

Targets:

* ``cortex-m4`` - ``make -C firmware mcu``, QEMU's ``mps2-an386`` (Cortex-M4F, CMSDK APB UART0 on the
  pty). QEMU runs with ``-icount shift=0``: virtual time advances 1 ns per guest instruction (and
  with real time while the guest sleeps in WFI), so the firmware's SysTick counts instructions and
  its ``bench`` control reports instruction counts, independent of how fast the host emulates.
* ``atmega2560`` - ``make -C firmware mcu-avr``, simavr (``build/simavr_pty``: USART0 on the pty,
  16 MHz). simavr is cycle-counting and times the UART by its baud rate; the firmware's Timer1
  counts CPU cycles, so ``bench`` reports cycles.
"""

from __future__ import annotations

import re
import select
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parents[1]
BUILD = FIRMWARE / "build"
ICOUNT_SHIFT = 0  # QEMU: 2**shift ns of virtual time per instruction


@dataclass(frozen=True)
class Target:
    name: str
    make_target: str
    tools: tuple[str, ...]
    headers: tuple[str, ...]
    tick_unit: str  # what the bench ticks count once converted by per_tick()

    @property
    def elf(self) -> Path:
        return BUILD / self.name / "rosfuse_demo.elf"

    def available(self) -> bool:
        """True when the cross toolchain and the emulator are installed."""
        return all(shutil.which(t) for t in self.tools) and all(Path(h).exists() for h in self.headers)

    def build(self) -> Path:
        """``make -C firmware <target>`` (raises CalledProcessError with its output on failure)."""
        subprocess.run(["make", "-s", "-C", str(FIRMWARE), self.make_target], check=True, capture_output=True,
                       text=True)
        return self.elf

    def command(self) -> tuple[list[str], re.Pattern]:
        if self.name == "cortex-m4":
            return ([self.tools[-1], "-M", "mps2-an386", "-nodefaults", "-nic", "none", "-display", "none",
                     "-monitor", "none", "-serial", "pty", "-icount", f"shift={ICOUNT_SHIFT},sleep=on",
                     "-kernel", str(self.elf)], re.compile(rb"char device redirected to (/dev/pts/\d+)"))
        return [str(BUILD / "simavr_pty"), str(self.elf), "atmega2560", "16000000"], re.compile(
            rb"^pty (/dev/pts/\d+)$", re.M)

    def per_tick(self, tick_hz: int) -> float:
        """Instructions (QEMU, under -icount) or cycles (simavr) per firmware tick."""
        if self.name == "cortex-m4":
            return 1e9 / tick_hz / 2**ICOUNT_SHIFT
        return 1.0  # Timer1 runs at the CPU clock


TARGETS = {
    "cortex-m4": Target("cortex-m4", "mcu", ("make", "arm-none-eabi-gcc", "qemu-system-arm"), (), "instructions"),
    "atmega2560": Target("atmega2560", "mcu-avr", ("make", "avr-gcc", "cc"),
                         ("/usr/include/simavr/sim_avr.h", "/usr/include/simavr/parts/uart_pty.h"), "cycles"),
}
CORTEX_M4 = TARGETS["cortex-m4"]


def run_unit_tests(timeout: float = 300.0) -> subprocess.CompletedProcess:
    """Build (``make -C firmware mcu-unit``) and run the library's unit tests on the Cortex-M4F in
    QEMU; their output comes back through semihosting."""
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "mcu-unit"], check=True, capture_output=True, text=True)
    return subprocess.run(["qemu-system-arm", "-M", "mps2-an386", "-nodefaults", "-nic", "none", "-display", "none",
                           "-monitor", "none", "-semihosting-config", "enable=on,target=native", "-kernel",
                           str(BUILD / "cortex-m4" / "test_rosfuse.elf")],
                          capture_output=True, text=True, timeout=timeout)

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


class EmulatedMcu:
    """A running emulated MCU: ``path`` is the pty the host opens (the MCU's UART)."""

    def __init__(self, target: Target = CORTEX_M4, timeout: float = 20.0) -> None:
        self.target = target
        cmd, pty_re = target.command()
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out = b""
        end = time.monotonic() + timeout
        while (m := pty_re.search(out)) is None:
            if self.proc.poll() is not None or time.monotonic() > end:
                self.close()
                raise RuntimeError(f"{cmd[0]} did not open a pty: {out!r}")
            if select.select([self.proc.stdout], [], [], 0.2)[0]:
                out += self.proc.stdout.read1(4096)
        self.path = m.group(1).decode()
        self.log = bytearray(out)  # the emulator's console, drained so that it never blocks on a pipe
        self._drains = [threading.Thread(target=self._drain, args=(f,), daemon=True)
                        for f in (self.proc.stdout, self.proc.stderr)]
        for t in self._drains:
            t.start()

    def _drain(self, f) -> None:
        while chunk := f.read1(4096):
            self.log += chunk
            del self.log[:-8192]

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
        for t in getattr(self, "_drains", ()):
            t.join(5)  # EOF once the emulator is gone
        for f in (self.proc.stdout, self.proc.stderr):
            f.close()

    def __enter__(self) -> EmulatedMcu:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
