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

* Through ROS (thesis 4.1.10: the variables "in the ROS namespace"): the same probes, MCU -> pty ->
  ``vaplan rosfuse bridge --bus ros1`` (a real ``rosmaster``) or ``--bus ros2`` (Cyclone DDS,
  loopback) -> a subscriber in another process, which takes CLOCK_MONOTONIC on receipt; median and
  p99 latency and loss at 100 Hz and 1 kHz.

A pty has no baud rate: these numbers are the software path (C writer, kernel tty, pyserial, Python
parser, and for the ROS rows TCPROS or DDS), not the USB link of the thesis.
Run: ``python -m benchmarks.bench_rosfuse`` (``--ros`` for the ROS rows only).
"""

from __future__ import annotations

import json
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


_ROS1_LISTENER = """
import json, sys, time
from vaplan.ros.ros1 import init_node, shutdown
init_node('bench_listener')
import rospy
from rosfuse_msgs.msg import Peripheral
out = []
def on(m):
    out.append((time.monotonic(), m.int_members[0], m.int_members[1], m.int_members[2]))
sub = rospy.Subscriber('/rosfuse/peripheral/lat', Peripheral, on, queue_size=100000, tcp_nodelay=True)
while sub.get_num_connections() == 0:
    time.sleep(0.02)
print('connected', flush=True)
sys.stdin.readline()
shutdown()
print(json.dumps(out), flush=True)
"""

_ROS2_LISTENER = """
import json, sys, time
from vaplan.ros.ros2 import Ros2Bus
bus = Ros2Bus()
out = []
sub = bus.subscribe('rosfuse/peripheral/lat', lambda m: out.append(
    (time.monotonic(), m.int_members[0], m.int_members[1], m.int_members[2])))
while not sub.reader.get_matched_publications():
    time.sleep(0.02)
print('connected', flush=True)
sys.stdin.readline()
bus.close()
print(json.dumps(out), flush=True)
"""


def _ros_session(bus: str, rate: float, count: int, env: dict, pad: int = 0) -> tuple[list[float], int, str]:
    """One probe run through ``vaplan rosfuse bridge --bus BUS``: (latencies s, received, MCU stderr)."""
    import sys

    master, slave = os.openpty()
    tty.setraw(slave)
    with tempfile.TemporaryDirectory() as d:
        cfg = Path(d) / "rosfuse.cfg"
        cfg.write_text(CONFIG.format(port=os.ttyname(slave)))
        bridge = subprocess.Popen([sys.executable, "-m", "vaplan", "rosfuse", "bridge", str(cfg), "--bus", bus],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        listener = subprocess.Popen([sys.executable, "-c", _ROS1_LISTENER if bus == "ros1" else _ROS2_LISTENER],
                                    env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        try:
            if listener.stdout.readline().strip() != "connected":
                raise RuntimeError(f"{bus} listener did not connect")
            mcu = subprocess.Popen([str(HOST), "mcu", "--fd", str(master), "--blocks", "0", "--pad", str(pad), "--rate",
                                    str(rate), "--count", str(count), "--linger", "0.5"], pass_fds=[master],
                                   stderr=subprocess.PIPE, text=True)
            _, err = mcu.communicate(timeout=count / rate + 30)
            time.sleep(1.0)
            out, _ = listener.communicate("done\n", timeout=60)
        finally:
            for p in (listener, bridge):
                if p.poll() is None:
                    p.send_signal(2)
                    try:
                        p.wait(20)
                    except subprocess.TimeoutExpired:
                        p.kill()
            os.close(master)
            os.close(slave)
    got = json.loads(out.strip().splitlines()[-1])
    lat = [t - (sec + nsec * 1e-9) for t, _seq, sec, nsec in got]
    return lat, len({seq for _t, seq, _s, _n in got}), err


def ros_rows(seconds: float = 3.0, buses: tuple[str, ...] = ("ros1", "ros2")) -> list[dict]:
    """Latency (median, p99) and loss pty -> ROS subscriber at 100 Hz and 1 kHz, per bus."""
    import numpy as np

    from vaplan.ros.master import RosMaster

    rows = []
    with RosMaster() as m:
        env = {**os.environ, **m.env, "ROS_DOMAIN_ID": str(100 + os.getpid() % 100)}
        src = str(ROOT / "src")
        env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        for bus in buses:
            base = None
            for label, rate in (("100Hz", 100.0), ("1kHz", 1000.0)):
                count = int(rate * seconds)
                lat, received, err = _ros_session(bus, rate, count, env)
                fields = dict(kv.split("=") for kv in err.split())
                sent = int(fields.get("sent", count))
                loss = 1.0 - received / sent if sent else float("nan")
                med = statistics.median(lat) if lat else float("nan")
                p99 = float(np.percentile(lat, 99)) if lat else float("nan")
                rows.append({"benchmark": f"rosfuse_{bus}_latency_{label}", "median_s": med,
                             "target": "loss 0 %", "baseline": f"rosfuse_{bus}_latency_100Hz" if base else None,
                             "ratio": med / base if base else None,
                             "note": f"p99 {p99 * 1e6:.0f} us, loss {loss * 100:.2f}% ({received}/{sent} probes, "
                                     f"MCU dropped {fields.get('dropped')})"})
                base = base or med
        if "ros1" in buses:
            rows.append(_ros_length_fit(env, count=int(100 * seconds)))
    return rows


def _ros_length_fit(env: dict, count: int, pads: tuple[int, ...] = (0, 20, 40, 62)) -> dict:
    """Thesis 4.1.8's "strict linear relation between packet length and delay", through ROS 1:
    median latency per probe length at 100 Hz, least-squares line and R^2."""
    import numpy as np

    from vaplan.rosfuse.protocol import Declaration, encode

    decl = Declaration("lat", (2, 2, 2, 1))
    xs, ys = [], []
    for pad in pads:
        lat, _received, _err = _ros_session("ros1", 100.0, count, env, pad=pad)
        if lat:
            xs.append(len(encode(decl, [count // 2, 1_000_000, 500_000_000, "x" * pad])))
            ys.append(statistics.median(lat) * 1e6)
    x, y = np.array(xs, float), np.array(ys)
    slope, intercept = np.polyfit(x, y, 1)
    pred = slope * x + intercept
    ss_tot = float(((y - y.mean()) ** 2).sum())
    r2 = 1.0 - float(((y - pred) ** 2).sum()) / ss_tot if ss_tot > 0 else float("nan")
    return {"benchmark": "rosfuse_ros1_latency_fit", "median_s": intercept * 1e-6, "target": "R^2 near 1 (thesis)",
            "baseline": None, "ratio": None,
            "note": f"slope {slope:.3f} us/byte, intercept {intercept:.1f} us, R^2 {r2:.3f} over {len(x)} lengths "
                    f"{int(x.min())}-{int(x.max())} B; medians " + ", ".join(f"{v:.0f}" for v in y) + " us"}


def run() -> list[dict]:
    _build()
    return latency_rows() + loss_rows() + mcu_rows() + ros_rows()


if __name__ == "__main__":  # pragma: no cover
    import sys

    _build()
    rows = ros_rows(seconds=float(sys.argv[2]) if len(sys.argv) > 2 else 3.0) if "--ros" in sys.argv else run()
    for r in rows:
        print(f"{r['benchmark']:32s} {r['median_s'] * 1e6:12.1f} us  {r['note']}")
