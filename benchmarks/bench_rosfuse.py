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
import sys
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


def _host_roundtrips(n: int) -> list[float]:
    """Control -> echo round trips with the host-built MCU program on a pty (the baseline)."""
    from vaplan.rosfuse.bridge import Bridge
    from vaplan.rosfuse.config import parse_config

    master, slave = os.openpty()
    tty.setraw(slave)
    mcu = subprocess.Popen([str(HOST), "mcu", "--fd", str(master), "--blocks", "0", "--rate", "1", "--count", "1000",
                            "--linger", "0"], pass_fds=[master], stderr=subprocess.PIPE, text=True)
    try:
        with Bridge(parse_config(CONFIG.format(port=os.ttyname(slave))), read_timeout_s=0.001) as bridge:
            bridge.open()
            return _roundtrips(bridge, n)
    finally:
        mcu.kill()
        mcu.communicate()
        os.close(master)
        os.close(slave)


def _emulated(em, target, n: int, bench_n: int, repeats: int, stream_s: float) -> dict:
    """Round trips (short, wide), bench counts and the back-to-back stream rate of one target."""
    from vaplan.rosfuse.bridge import Bridge
    from vaplan.rosfuse.config import parse_config

    out = {"format": [], "parse": []}
    with em.EmulatedMcu(target) as board:
        cfg = parse_config(f"<SERIAL>\n<COM>{board.path}\n<BAUD>115200\n" + em.DEMO_SECTIONS)
        with Bridge(cfg, read_timeout_s=0.001) as bridge:
            bridge.open()
            _roundtrips(bridge, 3)  # QEMU notices the opened pty within its 1 s reconnect poll
            out["rt"] = _roundtrips(bridge, n)
            out["wide"] = _roundtrips(bridge, n, wide=True)
            for _ in range(repeats):
                bridge.send("bench", [bench_n])
                got, end = [], time.monotonic() + 60
                while time.monotonic() < end and not any(m.name == "bench_result" for m in got):
                    got += bridge.poll()
                done, f_ticks, p_ticks, hz, out["length"] = [m for m in got if m.name == "bench_result"][-1].int_members
                out["format"].append(f_ticks * target.per_tick(hz) / done)
                out["parse"].append(p_ticks * target.per_tick(hz) / done)
            bridge.send("rate", [0])  # back to back: as fast as the emulated UART and the host take them
            got, t0 = [], time.perf_counter()
            while time.perf_counter() - t0 < stream_s:
                got += bridge.poll()
            out["wall"] = time.perf_counter() - t0
            out["blocks"] = sum(m.name.startswith("block_") for m in got)
            st = [m.int_members for m in got if m.name == "mcu_stats" and m.int_members[6] == 0]
            # rounds (2 blocks each) per second of the MCU's own clock: cycle-exact under simavr
            out["mcu_rate"] = (2 * (st[-1][1] - st[0][1]) / (st[-1][0] - st[0][0]) * 1000
                               if len(st) > 1 and st[-1][0] > st[0][0] else float("nan"))
    return out


def mcu_rows(n: int = 60, bench_n: int = 100, repeats: int = 3, stream_s: float = 2.0) -> list[dict]:
    """The firmware cross-compiled for the Cortex-M4F (qemu-system-arm, mps2-an386, -icount) and the
    ATmega2560 (simavr): instructions (QEMU) or cycles (simavr) per block_1 format and parse (the
    MCU's own ``bench`` control), the control -> echo round trip against the host-built MCU on a
    pty, its growth with packet length, and the back-to-back stream rate."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("mcu_emulator", ROOT / "firmware" / "tools" / "mcu_emulator.py")
    em = sys.modules.setdefault("mcu_emulator", importlib.util.module_from_spec(spec))
    spec.loader.exec_module(em)
    targets = [t for t in em.TARGETS.values() if t.available()]
    if not targets:
        return []
    host_rt = _host_roundtrips(n)
    host_med = statistics.median(host_rt)
    rows = [{"benchmark": "rosfuse_pty_host_roundtrip", "median_s": host_med, "target": "control -> echo",
             "baseline": None, "ratio": None,
             "note": f"{len(host_rt)}/{n} round trips, p90 {np_percentile(host_rt, 90) * 1e6:.0f} us; "
                     f"host-built MCU program"}]
    clock = {"cortex-m4": (180e6, "180 MHz (Teensy 3.6), at best 1 instruction per cycle"),
             "atmega2560": (16e6, "16 MHz")}
    for target in targets:
        target.build()
        r = _emulated(em, target, n, bench_n, repeats, stream_s)
        hz, clock_note = clock[target.name]
        uart_s = r["length"] * 10 / 115200
        for name in ("format", "parse"):
            med = statistics.median(r[name])
            rows.append({"benchmark": f"rosfuse_{target.name}_{name}_{r['length']}B", "median_s": med / hz,
                         "target": f"{target.tick_unit}-count bound", "baseline": None, "ratio": None,
                         "note": f"{med:.0f} {target.tick_unit} per packet (median of {repeats} x {bench_n}) -> at "
                                 f"most {hz / med:,.0f} packets/s at {clock_note}; a 115200 baud UART carries "
                                 f"{1 / uart_s:.0f}/s ({uart_s * 1e3:.2f} ms per packet)"})
        rt, wide = statistics.median(r["rt"]), statistics.median(r["wide"])
        extra = (44 + 50) - (14 + 20)  # bytes more in the wide control and echo
        rows.append({"benchmark": f"rosfuse_{target.name}_roundtrip", "median_s": rt, "target": "control -> echo",
                     "baseline": "rosfuse_pty_host_roundtrip", "ratio": rt / host_med,
                     "note": f"{len(r['rt'])}/{n} round trips, p90 {np_percentile(r['rt'], 90) * 1e6:.0f} us; pty + "
                             f"emulated UART + RX interrupt + main loop"})
        rows.append({"benchmark": f"rosfuse_{target.name}_roundtrip_wide", "median_s": wide,
                     "target": "linear in bytes", "baseline": f"rosfuse_{target.name}_roundtrip", "ratio": wide / rt,
                     "note": f"{len(r['wide'])}/{n} round trips with {extra} bytes more: {(wide - rt) / extra * 1e6:.1f} "
                             f"us per byte (a 115200 baud UART: {10 / 115200 * 1e6:.1f} us per byte)"})
        rows.append({"benchmark": f"rosfuse_{target.name}_stream", "median_s": r["wall"] / max(r["blocks"], 1),
                     "target": "emulator-bound", "baseline": None, "ratio": None,
                     "note": f"{r['blocks'] / r['wall']:.0f} block packets/s received back to back over "
                             f"{r['wall']:.1f} s of wall time; {r['mcu_rate']:.0f}/s by the MCU's clock"})
    return rows


def np_percentile(values, q: float) -> float:
    import numpy as np

    return float(np.percentile(values, q))


def run() -> list[dict]:
    _build()
    return latency_rows() + loss_rows() + mcu_rows()


if __name__ == "__main__":  # pragma: no cover
    with tempfile.TemporaryDirectory():
        for r in run():
            print(f"{r['benchmark']:32s} {r['median_s'] * 1e6:12.1f} us  {r['note']}")
