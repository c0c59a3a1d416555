"""ROSFuse over a pseudo-terminal (thesis 4.1.8: "strict linear relations between packet length and
delay"; 4.1.13: 4 blocks x 14 readings).

The MCU is ``firmware/build/rosfuse_host mcu`` (the C library, host-built) on the master side of a
pty; the host is :class:`vaplan.rosfuse.bridge.Bridge` (pyserial) on the slave side.

* Latency against packet length: probes ``&lat,SEQ,SEC,NSEC,<pad>`` stamped with CLOCK_MONOTONIC
  by the C program just before ``write``, received time taken by the bridge (same clock) when the
  bytes are handed to the parser. Median per length, then a least-squares line through the medians:
  slope (us/byte), intercept (us), R^2.
* Packet loss at the thesis load (4 blocks x 14 readings at 100 Hz) and at 10x (1000 Hz): packets
  received valid / packets the MCU had to send (a write that would block counts as dropped, like a
  full UART FIFO).

A pty has no baud rate: these numbers are the software path (C writer, kernel tty, pyserial, Python
parser), not the USB link of the thesis. Run: ``python -m benchmarks.bench_rosfuse``.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import tempfile
import time
import tty
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HOST = ROOT / "firmware" / "build" / "rosfuse_host"
CONFIG = """<SERIAL>
<COM>{port}
<BAUD>115200
<CONTROL>
<DEVICE_NAME>relays
<NUM_PARAMETERS>3
<DATA_TYPES>2,2,2
<PERIP>
<PERIP_NAME>lat
<NUM_READINGS>4
<DATA_TYPES>2,2,2,1
<PERIP>
<PERIP_NAME>relays_state
<NUM_READINGS>3
<DATA_TYPES>2,2,2
""" + "".join(
    f"<PERIP>\n<PERIP_NAME>block_{i}\n<NUM_READINGS>14\n<DATA_TYPES>2,2,2,2,2,2,2,0,0,0,0,0,0,2\n" for i in range(1, 5)
)
PADS = (0, 25, 50, 100, 150, 200)


def _build() -> None:
    subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), "host"], check=True, capture_output=True)


def _session(mcu_args: list[str], until, timeout: float):
    """Run the C MCU on a fresh pty against a Bridge; return (messages, mcu stderr, seconds)."""
    from vaplan.rosfuse.bridge import Bridge
    from vaplan.rosfuse.config import parse_config

    master, slave = os.openpty()
    tty.setraw(slave)
    cfg = parse_config(CONFIG.format(port=os.ttyname(slave)))
    got = []
    with Bridge(cfg, clock=time.monotonic, read_timeout_s=0.01) as bridge:
        bridge.open()
        t0 = time.perf_counter()
        mcu = subprocess.Popen([str(HOST), "mcu", "--fd", str(master), *mcu_args], pass_fds=[master],
                               stderr=subprocess.PIPE, text=True)
        os.close(master)
        end = time.monotonic() + timeout
        while time.monotonic() < end and (mcu.poll() is None or not until(got)):
            got += bridge.poll()
        got += bridge.poll()
        _, err = mcu.communicate(timeout=10)
        seconds = time.perf_counter() - t0
        stats = bridge.stats()
    os.close(slave)
    return got, err, seconds, stats


def latency_rows(n: int = 150, rate: float = 200.0) -> list[dict]:
    import numpy as np

    lengths, medians, rows = [], [], []
    for pad in PADS:
        got, _, _, _ = _session(["--blocks", "0", "--pad", str(pad), "--rate", str(rate), "--count", str(n),
                                 "--linger", "0.05"], lambda g: len(g) >= n, timeout=n / rate + 5)
        lat = [m.stamp - (m.int_members[1] + m.int_members[2] * 1e-9) for m in got if m.name == "lat"]
        if not lat:
            continue
        from vaplan.rosfuse.protocol import Declaration, encode

        decl = Declaration("lat", (2, 2, 2, 1))
        length = statistics.median(len(encode(decl, m.values())) for m in got if m.name == "lat")
        med = statistics.median(lat)
        lengths.append(length)
        medians.append(med)
        rows.append({"benchmark": f"rosfuse_latency_{int(length)}B", "median_s": med, "target": "linear in length",
                     "baseline": None, "ratio": None,
                     "note": f"{len(lat)}/{n} probes; p90 {np.percentile(lat, 90) * 1e6:.0f} us"})
    x, y = np.array(lengths, float), np.array(medians) * 1e6
    slope, intercept = np.polyfit(x, y, 1)
    pred = slope * x + intercept
    ss_res, ss_tot = float(((y - pred) ** 2).sum()), float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
    rows.append({"benchmark": "rosfuse_latency_fit", "median_s": intercept * 1e-6, "target": "R^2 near 1 (thesis)",
                 "baseline": None, "ratio": None,
                 "note": f"slope {slope:.3f} us/byte, intercept {intercept:.1f} us, R^2 {r2:.3f} over "
                         f"{len(x)} lengths {int(x.min())}-{int(x.max())} B"})
    return rows


def loss_rows(seconds: float = 3.0) -> list[dict]:
    rows, base = [], None
    for label, rate in (("100Hz", 100.0), ("1000Hz", 1000.0)):
        count = int(rate * seconds)
        want = 4 * count
        got, err, wall, stats = _session(["--blocks", "4", "--rate", str(rate), "--count", str(count),
                                          "--linger", "0.1"], lambda g, w=want: len(g) >= w, timeout=seconds + 10)
        blocks = sum(1 for m in got if m.name.startswith("block_"))
        loss = 1.0 - blocks / want
        fields = dict(kv.split("=") for kv in err.split())
        rows.append({"benchmark": f"rosfuse_loss_4x14_{label}", "median_s": wall,
                     "target": "loss 0 at 100 Hz", "baseline": "rosfuse_loss_4x14_100Hz" if base is not None else None,
                     "ratio": (loss / base) if base else None,
                     "note": f"loss {loss * 100:.3f}% ({blocks}/{want} packets, {want / seconds:.0f} pkt/s, "
                             f"MCU dropped {fields.get('dropped')}, malformed {stats.malformed})"})
        if base is None:
            base = loss
    return rows


def _roundtrips(bridge, n: int, wide: bool = False) -> list[float]:
    """Seconds from writing control ``relays`` to receiving the MCU's ``relays_state`` echo; with
    ``wide`` the three values have 11 characters each (a 44 byte control, 50 byte echo) instead of
    1-2 (14-15 and 20-21 bytes)."""
    out = []
    for i in range(n):
        t0 = time.perf_counter()
        bridge.send("relays", [i - 2**31, -(2**31), -(2**31)] if wide else [i, 0, 1])
        end = t0 + 5.0
        while time.perf_counter() < end:
            if any(m.name == "relays_state" and m.int_members[0] in (i, i - 2**31) for m in bridge.poll()):
                out.append(time.perf_counter() - t0)
                break
    return out


def qemu_rows(n: int = 60, bench_n: int = 200, repeats: int = 5, stream_s: float = 2.0) -> list[dict]:
    """The firmware cross-compiled for the Cortex-M4F under qemu-system-arm (mps2-an386, -icount):
    instructions per block_1 format and parse (the MCU's own ``bench`` control), the control ->
    echo round trip over pty + QEMU against the host-built MCU on a pty, and the stream rate."""
    import importlib.util

    from vaplan.rosfuse.bridge import Bridge
    from vaplan.rosfuse.config import parse_config

    spec = importlib.util.spec_from_file_location("qemu_mcu", ROOT / "firmware" / "tools" / "qemu_mcu.py")
    qm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(qm)
    if not qm.available():
        return []
    qm.build()
    rows = []
    # baseline: the same round trip with the host-built MCU program on a pty
    master, slave = os.openpty()
    tty.setraw(slave)
    mcu = subprocess.Popen([str(HOST), "mcu", "--fd", str(master), "--blocks", "0", "--rate", "1", "--count", "1000",
                            "--linger", "0"], pass_fds=[master], stderr=subprocess.PIPE, text=True)
    try:
        with Bridge(parse_config(CONFIG.format(port=os.ttyname(slave))), read_timeout_s=0.001) as bridge:
            bridge.open()
            host_rt = _roundtrips(bridge, n)
    finally:
        mcu.kill()
        mcu.communicate()
        os.close(master)
        os.close(slave)
    host_med = statistics.median(host_rt)
    with qm.QemuMcu() as board:
        cfg = parse_config(f"<SERIAL>\n<COM>{board.path}\n<BAUD>115200\n" + qm.DEMO_SECTIONS)
        with Bridge(cfg, read_timeout_s=0.001) as bridge:
            bridge.open()
            _roundtrips(bridge, 3)  # QEMU notices the opened pty within its 1 s reconnect poll
            qemu_rt = _roundtrips(bridge, n)
            qemu_wide = _roundtrips(bridge, n, wide=True)
            fmt, parse, length = [], [], 0
            for _ in range(repeats):
                bridge.send("bench", [bench_n])
                got, end = [], time.monotonic() + 30
                while time.monotonic() < end and not any(m.name == "bench_result" for m in got):
                    got += bridge.poll()
                done, f_ticks, p_ticks, hz, length = [m for m in got if m.name == "bench_result"][-1].int_members
                fmt.append(qm.instructions(f_ticks, hz) / done)
                parse.append(qm.instructions(p_ticks, hz) / done)
            bridge.send("rate", [0])  # back to back: as fast as the emulated UART and the host take them
            got, t0 = [], time.perf_counter()
            while time.perf_counter() - t0 < stream_s:
                got += bridge.poll()
            wall = time.perf_counter() - t0
            bridge.send("rate", [10])
    blocks = sum(m.name.startswith("block_") for m in got)
    mhz = 180e6  # Teensy 3.6 core clock; at best one instruction per cycle
    uart_s = length * 10 / 115200
    for name, per in (("format", fmt), ("parse", parse)):
        med = statistics.median(per)
        rows.append({"benchmark": f"rosfuse_qemu_m4_{name}_{length}B", "median_s": med / mhz,
                     "target": "instruction-count bound", "baseline": None, "ratio": None,
                     "note": f"{med:.0f} instructions per packet (median of {repeats} x {bench_n}) -> at most "
                             f"{mhz / med:,.0f} packets/s at 180 MHz; a 115200 baud UART carries "
                             f"{1 / uart_s:.0f}/s ({uart_s * 1e3:.2f} ms per packet)"})
    rows.append({"benchmark": "rosfuse_qemu_m4_roundtrip", "median_s": statistics.median(qemu_rt),
                 "target": "control -> echo", "baseline": "rosfuse_pty_host_roundtrip",
                 "ratio": statistics.median(qemu_rt) / host_med,
                 "note": f"{len(qemu_rt)}/{n} round trips, p90 {np_percentile(qemu_rt, 90) * 1e6:.0f} us; "
                         f"pty + QEMU chardev + RX interrupt + main loop"})
    extra = (44 + 50) - (14 + 20)  # bytes more in the wide control and echo
    slope = (statistics.median(qemu_wide) - statistics.median(qemu_rt)) / extra
    rows.append({"benchmark": "rosfuse_qemu_m4_roundtrip_wide", "median_s": statistics.median(qemu_wide),
                 "target": "linear in bytes", "baseline": "rosfuse_qemu_m4_roundtrip",
                 "ratio": statistics.median(qemu_wide) / statistics.median(qemu_rt),
                 "note": f"{len(qemu_wide)}/{n} round trips with {extra} bytes more: {slope * 1e6:.1f} us per byte "
                         f"(a 115200 baud UART: {10 / 115200 * 1e6:.1f} us per byte)"})
    rows.append({"benchmark": "rosfuse_pty_host_roundtrip", "median_s": host_med, "target": "control -> echo",
                 "baseline": None, "ratio": None,
                 "note": f"{len(host_rt)}/{n} round trips, p90 {np_percentile(host_rt, 90) * 1e6:.0f} us; "
                         f"host-built MCU program"})
    rows.append({"benchmark": "rosfuse_qemu_m4_stream", "median_s": wall / max(blocks, 1),
                 "target": "emulator-bound", "baseline": None, "ratio": None,
                 "note": f"{blocks / wall:.0f} block packets/s received back to back over {wall:.1f} s "
                         f"(bounded by QEMU's 1-byte UART model and the host, not by the MCU)"})
    return rows


def np_percentile(values, q: float) -> float:
    import numpy as np

    return float(np.percentile(values, q))


def run() -> list[dict]:
    _build()
    return latency_rows() + loss_rows() + qemu_rows()


if __name__ == "__main__":  # pragma: no cover
    with tempfile.TemporaryDirectory():
        for r in run():
            print(f"{r['benchmark']:32s} {r['median_s'] * 1e6:12.1f} us  {r['note']}")
