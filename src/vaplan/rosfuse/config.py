"""The ROSFuse configuration file of Fig. 4.13 (thesis 4.1.12-4.1.13).

::

    # Essential Serial port information
    <SERIAL>
      <COM>/dev/ttyACM0
      <BAUD>115200
    <CONTROL>
      <DEVICE_NAME>relays
      <NUM_PARAMETERS>3
      <DATA_TYPES>2,2,2
    <PERIP>
      <PERIP_NAME>block_1
      <NUM_READINGS>14
      <DATA_TYPES>2,2,2,2,2,2,2,0,0,0,0,0,0,2
      <UNITS>
      bool,bool,range,range,range,adc_raw,adc_raw,roll,pitch,yaw,accx,
      accy,accz,temperature

Rules (``docs/rosfuse.md`` has the full text): a line whose first non-blank character is ``#`` is a
comment; ``<SERIAL>``, ``<CONTROL>`` and ``<PERIP>`` open a section and stand alone on their line;
``<KEY>value`` sets a key of the open section, and lines that do not start with ``<`` continue the
value of the key before them (joined with a comma). Every error is an
:class:`~vaplan.errors.InputError` naming the file and the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from vaplan.errors import InputError
from vaplan.rosfuse.protocol import MAX_MEMBERS, NAME_RE, TYPE_NAMES, Declaration

#: Largest configuration file read (bytes).
MAX_CONFIG_BYTES = 1 << 20
#: Largest ``<BAUD>`` accepted (a C ``int``, what serial port APIs take).
MAX_BAUD = 2**31 - 1

__all__ = ["SerialConfig", "Config", "parse_config", "load_config"]

_SECTIONS = {
    "SERIAL": {"COM": True, "BAUD": True},
    "CONTROL": {"DEVICE_NAME": True, "NUM_PARAMETERS": True, "DATA_TYPES": True, "UNITS": False},
    "PERIP": {"PERIP_NAME": True, "NUM_READINGS": True, "DATA_TYPES": True, "UNITS": False},
}
_TAG_RE = re.compile(r"<([A-Za-z_]+)>(.*)\Z")


@dataclass(frozen=True)
class SerialConfig:
    """The ``<SERIAL>`` section: device path (``<COM>``) and ``<BAUD>`` rate.

    Attributes
    ----------
    port : str
        The serial device path.
    baud : int
        The baud rate.
    """

    port: str
    baud: int


@dataclass(frozen=True)
class Config:
    """A parsed configuration file: the serial link, the controls and the peripherals.

    Attributes
    ----------
    serial : SerialConfig
        The serial link.
    controls : tuple of Declaration
        The ``<CONTROL>`` entries (host -> MCU).
    peripherals : tuple of Declaration
        The ``<PERIP>`` entries (MCU -> host).
    source : str
        The file's name, for error messages.
    """

    serial: SerialConfig
    controls: tuple[Declaration, ...]
    peripherals: tuple[Declaration, ...]
    source: str = "<config>"

    def control(self, name: str) -> Declaration:
        for d in self.controls:
            if d.name == name:
                return d
        known = ", ".join(d.name for d in self.controls) or "none"
        raise InputError(f"unknown control {name!r} (declared: {known})", source=self.source, place="--control")

    def peripheral(self, name: str) -> Declaration:
        for d in self.peripherals:
            if d.name == name:
                return d
        raise KeyError(name)


@dataclass
class _Section:
    kind: str
    line: int
    keys: dict[str, tuple[int, str]]
    last_key: str | None = None


def _integer(text: str, lo: int, hi: int) -> int | None:
    """``text`` as a decimal integer in ``[lo, hi]``, else None -- decided on the digits, so a value
    of any length is refused without converting it (Python refuses past 4,300 digits)."""
    digits = text.strip()
    if not re.fullmatch(r"[0-9]+", digits):
        return None
    digits = digits.lstrip("0") or "0"
    if len(digits) > len(str(hi)):
        return None
    value = int(digits)
    return value if lo <= value <= hi else None


def _shown(text: str, limit: int = 40) -> str:
    """``text`` for an error message: stripped, quoted and cut to ``limit`` characters."""
    text = text.strip()
    return repr(text) if len(text) <= limit else f"{text[:limit]!r}... ({len(text):,} characters)"


def _split_list(value: str) -> list[str]:
    return [p.strip() for p in value.split(",")] if value.strip() else []


def _finish(sec: _Section, source: str) -> tuple[str, SerialConfig | tuple[Declaration, int]]:
    def err(msg: str, line: int = sec.line) -> InputError:
        return InputError(msg, source=source, place=f"line {line}")

    for key, required in _SECTIONS[sec.kind].items():
        if required and key not in sec.keys:
            raise err(f"<{sec.kind}> section lacks <{key}>")
    if sec.kind == "SERIAL":
        port_line, port = sec.keys["COM"]
        if not port.strip():
            raise err("<COM> is empty", port_line)
        baud_line, baud = sec.keys["BAUD"]
        rate = _integer(baud, 1, MAX_BAUD)
        if rate is None:
            raise err(f"<BAUD> must be a positive integer up to {MAX_BAUD}, got {_shown(baud)}", baud_line)
        return "SERIAL", SerialConfig(port.strip(), rate)
    name_key, num_key = ("DEVICE_NAME", "NUM_PARAMETERS") if sec.kind == "CONTROL" else ("PERIP_NAME", "NUM_READINGS")
    name_line, name = sec.keys[name_key]
    name = name.strip()
    if not NAME_RE.match(name):
        raise err(f"<{name_key}> {name!r} must match [A-Za-z_][A-Za-z0-9_]* (at most 31 characters)", name_line)
    num_line, num = sec.keys[num_key]
    count = _integer(num, 1, MAX_MEMBERS)
    if count is None:
        raise err(f"<{num_key}> must be an integer from 1 to {MAX_MEMBERS}, got {_shown(num)}", num_line)
    n = count
    types_line, types_text = sec.keys["DATA_TYPES"]
    codes = _split_list(types_text)
    for c in codes:
        if c not in ("0", "1", "2"):
            raise err(f"<DATA_TYPES> entries must be 0 (float), 1 (string) or 2 (int), got {c!r}", types_line)
    if len(codes) != n:
        raise err(f"<DATA_TYPES> lists {len(codes)} types but <{num_key}> is {n}", types_line)
    units: list[str] = []
    if "UNITS" in sec.keys:
        units_line, units_text = sec.keys["UNITS"]
        units = _split_list(units_text)
        if units and len(units) != n:
            raise err(f"<UNITS> lists {len(units)} units but <{num_key}> is {n}", units_line)
        if any(not u for u in units):
            raise err("<UNITS> has an empty entry", units_line)
    kind = "control" if sec.kind == "CONTROL" else "peripheral"
    decl = Declaration(name, tuple(int(c) for c in codes), tuple(units), kind)
    assert all(t in TYPE_NAMES for t in decl.data_types)
    return sec.kind, (decl, name_line)


def parse_config(text: str, *, source: str = "<config>") -> Config:
    """Parse the text of a Fig. 4.13 configuration file.

    Parameters
    ----------
    text : str
        The file's text.
    source : str, default "<config>"
        The name error messages give the file.

    Returns
    -------
    Config
        The declarations and settings the file holds.

    Raises
    ------
    InputError
        ``"<source>: line N: <problem>"`` for the first problem found.
    """
    sections: list[_Section] = []
    cur: _Section | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue

        def err(msg: str, _n: int = lineno) -> InputError:
            return InputError(msg, source=source, place=f"line {_n}")

        m = _TAG_RE.match(line)
        if line.startswith("<") and not m:
            raise err(f"cannot read tag in {line[:40]!r}")
        if m:
            tag, value = m.group(1).upper(), m.group(2).strip()
            if tag in _SECTIONS:
                if value:
                    raise err(f"<{tag}> opens a section and takes no value, got {value[:40]!r}")
                cur = _Section(tag, lineno, {})
                sections.append(cur)
                continue
            if cur is None:
                raise err(f"<{tag}> outside a section (start with <SERIAL>, <CONTROL> or <PERIP>)")
            if tag not in _SECTIONS[cur.kind]:
                allowed = ", ".join(f"<{k}>" for k in _SECTIONS[cur.kind])
                raise err(f"unknown tag <{tag}> in <{cur.kind}> (allowed: {allowed})")
            if tag in cur.keys:
                raise err(f"<{tag}> given twice in this <{cur.kind}> section (first on line {cur.keys[tag][0]})")
            cur.keys[tag] = (lineno, value)
            cur.last_key = tag
            continue
        # continuation of the previous key's value
        if cur is None or cur.last_key is None:
            raise err(f"text outside any tag: {line[:40]!r}")
        key_line, value = cur.keys[cur.last_key]
        if value and not value.endswith(","):
            value += ","
        cur.keys[cur.last_key] = (key_line, value + line)

    serial: SerialConfig | None = None
    controls: list[Declaration] = []
    peripherals: list[Declaration] = []
    seen: dict[str, int] = {}
    for sec in sections:
        kind, result = _finish(sec, source)
        if isinstance(result, SerialConfig):
            if serial is not None:
                raise InputError("a second <SERIAL> section", source=source, place=f"line {sec.line}")
            serial = result
            continue
        decl, name_line = result
        if decl.name in seen:
            raise InputError(
                f"name {decl.name!r} already declared on line {seen[decl.name]}", source=source, place=f"line {name_line}"
            )
        seen[decl.name] = name_line
        (controls if kind == "CONTROL" else peripherals).append(decl)
    if serial is None:
        raise InputError("no <SERIAL> section (it gives <COM> and <BAUD>)", source=source, place="line 1")
    return Config(serial, tuple(controls), tuple(peripherals), source)


def load_config(path: str | Path) -> Config:
    """Read and parse a configuration file (Fig. 4.13).

    Parameters
    ----------
    path : str or pathlib.Path
        The file.

    Returns
    -------
    Config
        What :func:`parse_config` returns for its text.

    Raises
    ------
    InputError
        For an unreadable or non-UTF-8 file, or the first problem in it.
    """
    from vaplan._files import read_regular

    data = read_regular(path, limit=MAX_CONFIG_BYTES, source=str(path), what="configuration file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError("not valid UTF-8", source=str(path), place=f"line {line}") from None
    return parse_config(text, source=str(path))
