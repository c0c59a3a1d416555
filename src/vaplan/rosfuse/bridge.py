"""The host side of ROSFuse (thesis 4.1.12): serial port <-> publish/subscribe.

The main loop alternately reads the serial queue, frames and parses peripheral packets
(Algorithm 4.6) and publishes them on ``rosfuse/peripheral/<name>``; a message published on
``rosfuse/control/<name>`` is formatted and written to the port. The link survives unplug/replug:
a read or write error closes the port, an unfinished packet is dropped (counted malformed), and the
bridge reopens the configured device path every ``reconnect_s`` until it is back.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from vaplan.errors import VaplanError, require
from vaplan.rosfuse.bus import Bus, Subscription, control_topic, peripheral_topic
from vaplan.rosfuse.config import Config
from vaplan.rosfuse.protocol import Malformed, Message, PacketStream, encode, encode_message

__all__ = ["Bridge", "BridgeStats", "LinkError"]


class LinkError(VaplanError):
    """The serial device cannot be opened or written."""


@dataclass(frozen=True)
class BridgeStats:
    """Counters of a bridge: valid peripheral packets, malformed packets, noise bytes, link events."""

    packets: int
    malformed: int
    skipped_bytes: int
    reconnects: int
    disconnects: int
    controls_sent: int
    controls_dropped: int
    reasons: dict


class Bridge:
    """Serial bridge driven by a :class:`~vaplan.rosfuse.config.Config`.

    Parameters
    ----------
    config : Config
        Controls, peripherals and the serial link (``<COM>``, ``<BAUD>``).
    port : str, optional
        Device path overriding the file's ``<COM>``.
    bus : Bus, optional
        Where peripherals are published and controls are taken from.
    reconnect_s : float
        Pause between attempts to reopen a lost device.
    read_timeout_s : float
        Longest a :meth:`poll` waits for bytes.
    clock : callable
        Header stamp source (seconds).
    """

    def __init__(
        self,
        config: Config,
        *,
        port: str | None = None,
        bus: Bus | None = None,
        reconnect_s: float = 0.2,
        read_timeout_s: float = 0.05,
        clock: Callable[[], float] = time.time,
    ):
        self._serial_mod = require("serial", "rosfuse")
        self.config = config
        self.port = port or config.serial.port
        self.baud = config.serial.baud
        self.bus = bus
        self.reconnect_s = reconnect_s
        self.read_timeout_s = read_timeout_s
        self.clock = clock
        self.stream = PacketStream(config.peripherals)
        self._controls = {d.name: d for d in config.controls}
        self._ser: Any = None  # a serial.Serial while the link is up (pyserial has no type stubs)
        self._write_lock = threading.Lock()
        self._next_attempt = 0.0
        self._ever_connected = False
        self.reconnects = 0
        self.disconnects = 0
        self.controls_sent = 0
        self.controls_dropped = 0
        self._subs: list[Subscription] = []
        if bus is not None:
            for d in config.controls:
                self._subs.append(bus.subscribe(control_topic(d.name), self._on_control))

    # ---- link -------------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        return self._ser is not None

    def open(self) -> None:
        """Open the device now; raises :class:`LinkError` if it cannot be opened."""
        serial = self._serial_mod
        try:
            ser = serial.Serial(self.port, self.baud, timeout=self.read_timeout_s, write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError, OverflowError) as exc:
            raise LinkError(f"{self.port}: cannot open: {exc}") from None
        self._ser = ser
        if self._ever_connected:
            self.reconnects += 1
        self._ever_connected = True

    def wait_open(self, timeout_s: float | None = None) -> None:
        """Retry :meth:`open` until it succeeds or ``timeout_s`` passes (then raise LinkError)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            try:
                self.open()
                return
            except LinkError:
                if deadline is not None and time.monotonic() >= deadline:
                    raise
                time.sleep(self.reconnect_s)

    def _lost(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            self.disconnects += 1
            try:
                ser.close()
            except Exception:  # noqa: BLE001 - the device is gone already
                pass
        self.stream.reset()
        self._next_attempt = time.monotonic() + self.reconnect_s

    def close(self) -> None:
        for s in self._subs:
            s.close()
        self._subs.clear()
        ser, self._ser = self._ser, None
        if ser is not None:
            ser.close()

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- receive ----------------------------------------------------------------------------
    def poll(self) -> list[Message]:
        """Read what the port holds (waiting at most ``read_timeout_s``), publish and return it.

        When the link is down, tries to reopen it (at most every ``reconnect_s``).
        """
        if self._ser is None:
            now = time.monotonic()
            if now < self._next_attempt:
                time.sleep(min(self.read_timeout_s, self._next_attempt - now))
                return []
            try:
                self.open()
            except LinkError:
                self._next_attempt = time.monotonic() + self.reconnect_s
                return []
        serial = self._serial_mod
        try:
            data = self._ser.read(self._ser.in_waiting or 1)
        except (serial.SerialException, OSError, TypeError, AttributeError):
            self._lost()
            return []
        if not data:
            return []
        events = self.stream.feed(data, stamp=self.clock())
        out = [e for e in events if not isinstance(e, Malformed)]
        if self.bus is not None:
            for m in out:
                self.bus.publish(peripheral_topic(m.name), m)
        return out

    def run(self, stop: threading.Event, on_message: Callable[[Message], None] | None = None) -> None:
        """Poll until ``stop`` is set."""
        while not stop.is_set():
            for m in self.poll():
                if on_message is not None:
                    on_message(m)

    # ---- transmit ---------------------------------------------------------------------------
    def _write(self, packet: bytes) -> None:
        serial = self._serial_mod
        with self._write_lock:
            if self._ser is None:
                raise LinkError(f"{self.port}: not connected")
            try:
                self._ser.write(packet)
                self._ser.flush()
            except (serial.SerialException, OSError) as exc:
                self._lost()
                raise LinkError(f"{self.port}: write failed: {exc}") from None
        self.controls_sent += 1

    def send(self, name: str, values: Sequence) -> bytes:
        """Write control ``name`` with ``values`` in packet order; returns the packet written.

        Raises ``InputError`` (unknown control), ``ValueError`` (values do not fit the declaration)
        or :class:`LinkError`.
        """
        packet = encode(self.config.control(name), values)
        self._write(packet)
        return packet

    def send_message(self, message: Message) -> bytes:
        packet = encode_message(self.config.control(message.name), message)
        self._write(packet)
        return packet

    def _on_control(self, message: Message) -> None:
        try:
            self.send_message(message)
        except (LinkError, ValueError, VaplanError):
            self.controls_dropped += 1

    # ---- counters ---------------------------------------------------------------------------
    def stats(self) -> BridgeStats:
        s = self.stream
        return BridgeStats(
            packets=s.packets,
            malformed=s.malformed,
            skipped_bytes=s.skipped_bytes,
            reconnects=self.reconnects,
            disconnects=self.disconnects,
            controls_sent=self.controls_sent,
            controls_dropped=self.controls_dropped,
            reasons=dict(s.reasons),
        )
