"""A pretend ROSFuse device on a pseudo-terminal, for working without the hardware
(``vaplan rosfuse fake-device CONFIG``).

:class:`FakeDevice` opens a pty pair and plays the MCU side of a configuration: every round it
writes one packet of every ``<PERIP>`` with :func:`fake_values` (a deterministic pattern, so tests
can check every value), and it parses what the host writes with the same
:class:`~vaplan.rosfuse.protocol.PacketStream` as the bridge, declared with the configuration's
``<CONTROL>`` entries. A control ``NAME`` is answered at once with the peripheral ``NAME_state``
when the configuration declares one with the same data types (the thesis' relay board answers
``relays`` with ``relays_state`` this way in ``examples/rosfuse/sensor_blocks.cfg``).

The host opens :attr:`FakeDevice.path` (or ``link``, a symlink to it, so a configuration's
``<COM>`` can name a stable path) like a serial device. While nobody holds the pty open its
output is dropped, as a line nobody listens to; a write the pty cannot take at once drops that
packet (a full UART FIFO). Both are counted in ``dropped``.
"""

from __future__ import annotations

import errno
import os
import select
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass

from vaplan._checks import check_number
from vaplan.errors import InputError
from vaplan.rosfuse.config import Config
from vaplan.rosfuse.protocol import FLOAT, INT, Declaration, Message, PacketStream, encode

__all__ = ["FakeDevice", "FakeStats", "fake_values"]


def fake_values(decl: Declaration, index: int, round_: int) -> list[float | str | int]:
    """The values the fake device sends for the ``index``-th peripheral in round ``round_``.

    Member *k* is ``(7 round + 13 k + index) mod 1024`` for an int (``mod 2`` when its unit is
    ``bool``), ``(round mod 1000) / 100 - k`` (rounded to 2 decimals) for a float and
    ``"r<round>"`` for a string.

    Examples
    --------
    >>> fake_values(Declaration("p", (2, 0, 1, 2), units=("cm", "V", "text", "bool")), 1, 3)
    [22, -0.97, 'r3', 1]
    """
    out: list[float | str | int] = []
    units = decl.units or ("",) * decl.number_members
    for k, t in enumerate(decl.data_types):
        if t == INT:
            out.append((7 * round_ + 13 * k + index) % (2 if units[k] == "bool" else 1024))
        elif t == FLOAT:
            out.append(round((round_ % 1000) * 0.01 - k, 2))
        else:
            out.append(f"r{round_}")
    return out


@dataclass(frozen=True)
class FakeStats:
    """Counters of a fake device: rounds played, packets written and dropped, controls received
    (valid) and malformed packets received."""

    rounds: int
    sent: int
    dropped: int
    controls: int
    malformed: int

    def to_dict(self) -> dict:
        return {"rounds": self.rounds, "sent": self.sent, "dropped": self.dropped, "controls": self.controls,
                "malformed": self.malformed}


class FakeDevice:
    """The MCU side of a configuration, played on a pseudo-terminal.

    Parameters
    ----------
    config : Config
        Its ``<PERIP>`` entries are sent, its ``<CONTROL>`` entries are received.
    rate : float
        Rounds per second (each round sends every peripheral once).
    link : str, optional
        Also make a symlink at this path to the pty (removed by :meth:`close`). An existing path is
        refused, unless it is a symlink to a pty that no longer exists (left by a killed run).
    """

    def __init__(self, config: Config, *, rate: float = 10.0, link: str | None = None):
        rate = check_number(rate, "the rate", low=0, high=10_000, low_open=True, place="--rate")
        self.config = config
        self.rate = rate
        self.stream = PacketStream(config.controls)
        peripherals = {d.name: d for d in config.peripherals}
        self.answers: dict[str, Declaration] = {}
        for c in config.controls:
            state = peripherals.get(f"{c.name}_state")
            if state is not None and state.data_types == c.data_types:
                self.answers[c.name] = state
        self._master, slave = os.openpty()
        try:
            tty.setraw(slave)
            self.path = os.ttyname(slave)
        finally:
            os.close(slave)  # the host opens the pty by its path; none open means nobody listens
        os.set_blocking(self._master, False)
        self._poll = select.poll()
        self._poll.register(self._master, select.POLLIN)
        self.link = None
        if link is not None:
            try:
                _make_link(link, self.path)
            except BaseException:
                os.close(self._master)
                raise
            self.link = link
        self.rounds = self.sent = self.dropped = self.controls = 0

    def listening(self) -> bool:
        """Whether some process holds the pty open (the host side)."""
        return not any(ev & select.POLLHUP for _, ev in self._poll.poll(0))

    def _write(self, packet: bytes) -> None:
        if not self.listening():
            self.dropped += 1
            return
        try:
            n = os.write(self._master, packet)
        except BlockingIOError:
            self.dropped += 1
            return
        except OSError as exc:
            if exc.errno != errno.EIO:  # EIO: the host closed the pty meanwhile
                raise
            self.dropped += 1
            return
        if n < len(packet):  # finish a packet once begun, so the stream stays framed
            rest = memoryview(packet)[n:]
            deadline = time.monotonic() + 0.5
            while rest and time.monotonic() < deadline:
                try:
                    rest = rest[os.write(self._master, rest):]
                except (BlockingIOError, InterruptedError):
                    select.select([], [self._master], [], 0.05)
                except OSError:
                    break
        self.sent += 1

    def play_round(self) -> None:
        """Send one packet of every peripheral (:func:`fake_values` of this round)."""
        for i, d in enumerate(self.config.peripherals):
            self._write(encode(d, fake_values(d, i, self.rounds)))
        self.rounds += 1

    def receive(self, timeout: float = 0.0) -> list[Message]:
        """Read what the host wrote (waiting at most ``timeout`` s); answer and return the controls."""
        if not self._poll.poll(max(0, int(timeout * 1000))):
            return []
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError as exc:  # EIO: nobody holds the pty open
            if exc.errno != errno.EIO:
                raise
            time.sleep(min(timeout, 0.05))
            return []
        got = [m for m in self.stream.feed(data, stamp=time.time()) if isinstance(m, Message)]
        for m in got:
            self.controls += 1
            answer = self.answers.get(m.name)
            if answer is not None:
                self._write(encode(answer, m.values()))
        return got

    def run(self, stop: threading.Event, *, count: int | None = None,
            on_control: Callable[[Message], None] | None = None) -> None:
        """Play rounds at :attr:`rate` and answer controls until ``stop`` is set (or ``count``
        rounds were played)."""
        period = 1.0 / self.rate
        next_round = time.monotonic()
        while not stop.is_set() and (count is None or self.rounds < count):
            now = time.monotonic()
            if now >= next_round:
                self.play_round()
                next_round = max(next_round + period, now - period)  # no burst after a stall
            for m in self.receive(timeout=min(0.05, max(0.0, next_round - time.monotonic()))):
                if on_control is not None:
                    on_control(m)

    def stats(self) -> FakeStats:
        return FakeStats(self.rounds, self.sent, self.dropped, self.controls, self.stream.malformed)

    def close(self) -> None:
        """Remove the link (if it still points at this pty) and close the pty: the device is unplugged."""
        if self.link is not None:
            try:
                if os.readlink(self.link) == self.path:
                    os.unlink(self.link)
            except OSError:
                pass
            self.link = None
        if self._master >= 0:
            os.close(self._master)
            self._master = -1

    def __enter__(self) -> FakeDevice:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _make_link(link: str, target: str) -> None:
    """Symlink ``link`` -> ``target``; replaces only a symlink whose target is gone."""
    if os.path.lexists(link):
        if not (os.path.islink(link) and not os.path.exists(link)):
            raise InputError(f"{link} exists (remove it, or choose another path)", place="--link")
        tmp = f"{link}.{os.getpid()}.tmp"
        try:
            os.symlink(target, tmp)
            os.replace(tmp, link)
        except OSError as exc:
            raise InputError(f"{link}: cannot link: {exc.strerror or exc}", place="--link") from None
        return
    try:
        os.symlink(target, link)
    except OSError as exc:
        raise InputError(f"{link}: cannot link: {exc.strerror or exc}", place="--link") from None
