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
value of the key before them (joined with a comma). ``<NAMES>`` (optional, a vaplan addition) names
a section's members; without it they are named after their ``<UNITS>``. Every error is an
:class:`~vaplan.errors.InputError` naming the file and the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from vaplan.errors import InputError
from vaplan.rosfuse.protocol import MAX_MEMBERS, NAME_RE, Declaration, duplicate_name, member_names

#: Largest configuration file read (bytes).
MAX_CONFIG_BYTES = 1 << 20

__all__ = ["SerialConfig", "Config", "parse_config", "load_config"]

_SECTIONS = {
    "SERIAL": {"COM": True, "BAUD": True},
    "CONTROL": {"DEVICE_NAME": True, "NUM_PARAMETERS": True, "DATA_TYPES": True, "UNITS": False, "NAMES": False},
    "PERIP": {"PERIP_NAME": True, "NUM_READINGS": True, "DATA_TYPES": True, "UNITS": False, "NAMES": False},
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
    keys: dict[str, tuple[int, list[str]]]  # key -> (its line, the pieces of its value)
    last_key: str | None = None

    def value(self, key: str) -> tuple[int, str]:
        """A key's line and value; continuation pieces are joined with a comma (unless one ends it)."""
        line, pieces = self.keys[key]
        out: list[str] = []
        for p in pieces:
            if out and not out[-1].endswith(","):
                out.append(",")
            out.append(p)
        return line, "".join(out)


def _split_list(value: str) -> list[str]:
    return [p.strip() for p in value.split(",")] if value.strip() else []


def _shown(text: str) -> str:
    """``repr`` of a value for an error message, cut to 40 characters (its length said when cut)."""
    return repr(text) if len(text) <= 40 else f"{text[:40]!r}... ({len(text)} characters)"


#: Largest ``<BAUD>``: pyserial passes the rate to the kernel as a C ``int``.
MAX_BAUD = 2**31 - 1


def _bounded_int(text: str, low: int, high: int) -> int | None:
    """The decimal integer ``text`` if it lies in [low, high], else None.

    Digits are counted before ``int()`` runs, so a 5,000-digit value is out of range, not a
    ``ValueError`` of Python's integer-string limit.
    """
    if not re.fullmatch(r"[0-9]+", text):
        return None
    digits = text.lstrip("0") or "0"
    if len(digits) > len(str(high)):
        return None
    value = int(digits)
    return value if low <= value <= high else None


# C0 controls other than TAB, DEL, C1 controls, and the Unicode line and paragraph separators: a
# configuration has no use for them, and they would move line numbers or reach a terminal raw.
_CONTROL_RE = re.compile("[\x00-\x08\x0a-\x1f\x7f-\x9f\u2028\u2029]")


def _finish(sec: _Section, source: str) -> tuple[str, SerialConfig | tuple[Declaration, int]]:
    def err(msg: str, line: int = sec.line) -> InputError:
        return InputError(msg, source=source, place=f"line {line}")

    for key, required in _SECTIONS[sec.kind].items():
        if required and key not in sec.keys:
            raise err(f"<{sec.kind}> section lacks <{key}>")
    if sec.kind == "SERIAL":
        port_line, port = sec.value("COM")
        if not port.strip():
            raise err("<COM> is empty", port_line)
        baud_line, baud = sec.value("BAUD")
        rate = _bounded_int(baud.strip(), 1, MAX_BAUD)
        if rate is None:
            raise err(f"<BAUD> must be a positive integer of at most {MAX_BAUD}, got {_shown(baud.strip())}", baud_line)
        return "SERIAL", SerialConfig(port.strip(), rate)
    name_key, num_key = ("DEVICE_NAME", "NUM_PARAMETERS") if sec.kind == "CONTROL" else ("PERIP_NAME", "NUM_READINGS")
    name_line, name = sec.value(name_key)
    name = name.strip()
    if not NAME_RE.match(name):
        raise err(f"<{name_key}> {_shown(name)} must match [A-Za-z_][A-Za-z0-9_]* (at most 31 characters)",
                  name_line)
    num_line, num = sec.value(num_key)
    n = _bounded_int(num.strip(), 1, MAX_MEMBERS)
    if n is None:
        raise err(f"<{num_key}> must be an integer from 1 to {MAX_MEMBERS}, got {_shown(num.strip())}", num_line)
    types_line, types_text = sec.value("DATA_TYPES")
    codes = _split_list(types_text)
    for c in codes:
        if c not in ("0", "1", "2"):
            raise err(f"<DATA_TYPES> entries must be 0 (float), 1 (string) or 2 (int), got {_shown(c)}", types_line)
    if len(codes) != n:
        raise err(f"<DATA_TYPES> lists {len(codes)} types but <{num_key}> is {n}", types_line)
    units: list[str] = []
    if "UNITS" in sec.keys:
        units_line, units_text = sec.value("UNITS")
        units = _split_list(units_text)
        if units and len(units) != n:
            raise err(f"<UNITS> lists {len(units)} units but <{num_key}> is {n}", units_line)
        if any(not u for u in units):
            raise err("<UNITS> has an empty entry", units_line)
    names: list[str] = []
    if "NAMES" in sec.keys:
        names_line, names_text = sec.value("NAMES")
        names = _split_list(names_text)
        if len(names) != n:
            raise err(f"<NAMES> lists {len(names)} names but <{num_key}> is {n}", names_line)
        for m in names:
            if not NAME_RE.match(m):
                raise err(f"<NAMES> entry {_shown(m)} must match [A-Za-z_][A-Za-z0-9_]* (at most 31 characters)",
                          names_line)
        clash = duplicate_name(names)
        if clash is not None:
            raise err(f"<NAMES> gives members {clash[0]} and {clash[1]} the same name {_shown(names[clash[0]])}",
                      names_line)
    elif units:
        clash = duplicate_name(member_names(units, n))
        if clash is not None:
            i, j = clash
            raise err(f"<UNITS> would give members {i} and {j} the same name "
                      f"{_shown(member_names(units, n)[i])} (rename one unit, or add <NAMES>)", units_line)
    kind = "control" if sec.kind == "CONTROL" else "peripheral"
    try:
        decl = Declaration(name, tuple(int(c) for c in codes), tuple(units), kind, tuple(names))
    except ValueError as exc:  # every rule is checked above; this keeps a missed one to one line
        raise err(str(exc)) from None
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
    for lineno, raw in enumerate(text.split("\n"), start=1):
        line = raw.removesuffix("\r").strip(" \t")

        def err(msg: str, _n: int = lineno) -> InputError:
            return InputError(msg, source=source, place=f"line {_n}")

        bad = _CONTROL_RE.search(line)
        if bad:
            raise err(f"control character U+{ord(bad.group(0)):04X} (a configuration holds printable text)")
        if not line or line.startswith("#"):
            continue
        m = _TAG_RE.match(line)
        if line.startswith("<") and not m:
            raise err(f"cannot read tag in {_shown(line)}")
        if m:
            tag, value = m.group(1).upper(), m.group(2).strip()
            if tag in _SECTIONS:
                if value:
                    raise err(f"<{tag}> opens a section and takes no value, got {_shown(value)}")
                cur = _Section(tag, lineno, {})
                sections.append(cur)
                continue
            if cur is None:
                raise err(f"<{_shown(tag)[1:-1]}> outside a section (start with <SERIAL>, <CONTROL> or <PERIP>)")
            if tag not in _SECTIONS[cur.kind]:
                allowed = ", ".join(f"<{k}>" for k in _SECTIONS[cur.kind])
                raise err(f"unknown tag <{_shown(tag)[1:-1]}> in <{cur.kind}> (allowed: {allowed})")
            if tag in cur.keys:
                raise err(f"<{tag}> given twice in this <{cur.kind}> section (first on line {cur.keys[tag][0]})")
            cur.keys[tag] = (lineno, [value] if value else [])
            cur.last_key = tag
            continue
        # continuation of the previous key's value
        if cur is None or cur.last_key is None:
            raise err(f"text outside any tag: {_shown(line)}")
        cur.keys[cur.last_key][1].append(line)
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
                f"name {decl.name!r} already declared on line {seen[decl.name]}", source=source,
                place=f"line {name_line}"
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
