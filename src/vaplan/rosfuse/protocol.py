"""The ROSFuse wire protocol: packets, escaping and the Fig. 4.12 message layout (thesis 4.1.9-4.1.10).

A packet is ``&`` LABEL (``,`` FIELD)* EOL where EOL is ``\\n`` (``\\r\\n`` accepted), e.g.
``&block_1,1,0,120,...\\n`` (Fig. 4.11). The full specification, including the maximum length and the
escapes of separator characters inside string fields, is ``docs/rosfuse.md``; this module is its
reference implementation and the C library in ``firmware/`` follows it byte for byte.

Everything here is pure: :func:`parse_packet` turns one packet body into a :class:`Message` or raises
:class:`MalformedPacket`; :class:`PacketStream` is the byte-stream framing of Algorithm 4.6 (skip to the
next ``&``, read to EOL) with bounded memory.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import cast

__all__ = [
    "FLOAT",
    "STRING",
    "INT",
    "TYPE_NAMES",
    "MAX_PACKET",
    "MAX_MEMBERS",
    "MAX_NAME",
    "INT_MIN",
    "INT_MAX",
    "Declaration",
    "Message",
    "member_names",
    "MalformedPacket",
    "Malformed",
    "escape",
    "unescape",
    "format_float",
    "encode",
    "encode_message",
    "parse_packet",
    "coerce_values",
    "PacketStream",
]

#: Type codes of Fig. 4.13 (0 and 2 by its example; 1 = string is inferred from the order of the
#: arrays in Fig. 4.12: float, string, int).
FLOAT, STRING, INT = 0, 1, 2
TYPE_NAMES = {FLOAT: "float", STRING: "string", INT: "int"}

#: Longest packet in bytes, from its ``&`` to its ``\n`` inclusive (a ``\r`` before it counts).
MAX_PACKET = 256
#: Most members (fields after the label) one packet may declare.
MAX_MEMBERS = 32
#: Longest label (device or peripheral name) in characters.
MAX_NAME = 31
INT_MIN, INT_MAX = -(2**31), 2**31 - 1

START, SEP, EOL, CR, ESC = b"&"[0], b","[0], b"\n"[0], b"\r"[0], b"\\"[0]

NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,30}\Z")
_FLOAT_RE = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
_INT_RE = re.compile(r"[+-]?[0-9]+\Z")
_CONTROL_RE = re.compile(r"[\x00-\x1f\x7f]")

#: Escape letter -> character. Escaped text never contains a raw ``&``, ``,``, CR or LF, so framing
#: and field splitting never look at escapes.
_UNESCAPES = {"\\": "\\", "c": ",", "a": "&", "n": "\n", "r": "\r", "t": "\t"}
_ESCAPES = {v: "\\" + k for k, v in _UNESCAPES.items()}
_ESCAPE_RE = re.compile(r"\\(.?)", re.DOTALL)
_NEEDS_ESCAPE_RE = re.compile(r"[\\,&\n\r\t]")


class MalformedPacket(ValueError):
    """A packet breaks the protocol; ``reason`` is a short fixed code, ``detail`` says more."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}" if detail else reason)


def member_names(units: Sequence[str], number_members: int) -> tuple[str, ...]:
    """Names of a declaration's members in packet order, from its ``<UNITS>`` labels.

    A label names its member; a label given more than once is suffixed ``_0``, ``_1``, ... in packet
    order (``bool_0``, ``bool_1``); without units the members are ``m0``, ``m1``, ...

    Parameters
    ----------
    units : sequence of str
        One label per member, or empty.
    number_members : int
        The member count.

    Returns
    -------
    tuple of str
        One name per member (not checked for uniqueness: :class:`Declaration` does that).

    Examples
    --------
    >>> member_names(("bool", "bool", "range"), 3)
    ('bool_0', 'bool_1', 'range')
    >>> member_names((), 2)
    ('m0', 'm1')
    """
    if not units:
        return tuple(f"m{i}" for i in range(number_members))
    totals: dict[str, int] = {}
    for u in units:
        totals[u] = totals.get(u, 0) + 1
    seen: dict[str, int] = {}
    out = []
    for u in units:
        if totals[u] > 1:
            out.append(f"{u}_{seen.get(u, 0)}")
            seen[u] = seen.get(u, 0) + 1
        else:
            out.append(u)
    return tuple(out)


def duplicate_name(names: Sequence[str]) -> tuple[int, int] | None:
    """The packet positions of the first two members that share a name, or None."""
    first: dict[str, int] = {}
    for i, n in enumerate(names):
        if n in first:
            return first[n], i
        first[n] = i
    return None


@dataclass(frozen=True)
class Declaration:
    """One ``<CONTROL>`` or ``<PERIP>`` entry of the configuration file (Fig. 4.13).

    Parameters
    ----------
    name : str
        Packet label, ``[A-Za-z_][A-Za-z0-9_]*``, at most 31 characters.
    data_types : tuple of int
        Type code per member in packet order: 0 = float, 1 = string, 2 = int.
    units : tuple of str
        One unit label per member, or empty when the file gives none.
    kind : str
        ``"control"`` (host to MCU) or ``"peripheral"`` (MCU to host).
    names : tuple of str
        One name per member (``<NAMES>``, a vaplan addition to Fig. 4.13), or empty: the members are
        then named after their units (:func:`member_names`).
    """

    name: str
    data_types: tuple[int, ...]
    units: tuple[str, ...] = ()
    kind: str = "peripheral"
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not NAME_RE.match(self.name):
            raise ValueError(f"bad name {self.name!r}: use [A-Za-z_][A-Za-z0-9_]*, at most {MAX_NAME} characters")
        if not 1 <= len(self.data_types) <= MAX_MEMBERS:
            raise ValueError(f"{self.name}: needs 1 to {MAX_MEMBERS} members, got {len(self.data_types)}")
        if any(t not in TYPE_NAMES for t in self.data_types):
            raise ValueError(f"{self.name}: type codes must be 0, 1 or 2")
        if self.units and len(self.units) != len(self.data_types):
            raise ValueError(f"{self.name}: {len(self.units)} units for {len(self.data_types)} members")
        if self.names and len(self.names) != len(self.data_types):
            raise ValueError(f"{self.name}: {len(self.names)} names for {len(self.data_types)} members")
        bad = next((n for n in self.names if not NAME_RE.match(n)), None)
        if bad is not None:
            raise ValueError(f"{self.name}: member name {bad!r} must match [A-Za-z_][A-Za-z0-9_]* "
                             f"(at most {MAX_NAME} characters)")
        clash = duplicate_name(self.member_names)
        if clash is not None:
            i, j = clash
            raise ValueError(f"{self.name}: members {i} and {j} would both be named {self.member_names[i]!r}")
        if self.kind not in ("control", "peripheral"):
            raise ValueError(f"kind must be 'control' or 'peripheral', got {self.kind!r}")

    @property
    def number_members(self) -> int:
        return len(self.data_types)

    @property
    def member_names(self) -> tuple[str, ...]:
        """The members' names in packet order: ``names``, else :func:`member_names` of the units."""
        return self.names or member_names(self.units, self.number_members)

    def record(self, message: Message) -> dict:
        """The ``vaplan rosfuse echo`` line of a message of this declaration.

        Parameters
        ----------
        message : Message
            A message with this declaration's name and types.

        Returns
        -------
        dict
            ``{"name", "stamp", "fields"}``; ``fields`` maps each member's name, in packet order,
            to ``{"value": ..., "unit": ...}`` (``unit`` is None when the file gives no units).

        Examples
        --------
        >>> d = Declaration("arm", (0, 2), units=("deg", "count"), names=("elbow", "grips"))
        >>> d.record(Message.from_values(d, [12.5, 3]))["fields"]
        {'elbow': {'value': 12.5, 'unit': 'deg'}, 'grips': {'value': 3, 'unit': 'count'}}
        """
        if message.name != self.name or tuple(message.data_types) != self.data_types:
            raise ValueError(f"message {message.name!r} does not match declaration {self.name!r}")
        units: Sequence[str | None] = self.units or [None] * self.number_members
        fields = {n: {"value": v, "unit": u}
                  for n, v, u in zip(self.member_names, message.values(), units, strict=True)}
        return {"name": self.name, "stamp": message.stamp, "fields": fields}


_FILLERS: tuple[float | str | int, ...] = (0.0, "", 0)  # by type code: FLOAT, STRING, INT
_ARRAYS = ("float_members", "string_members", "int_members")


@dataclass(frozen=True)
class Message:
    """The Control / Peripheral message of Fig. 4.12 (thesis 4.1.10).

    Each of ``float_members``, ``string_members`` and ``int_members`` has ``number_members``
    elements, and member *i* sits at index *i* of the array its ``data_types[i]`` selects: "if the
    4th member of a packet is an integer, then it will be stored in the 4th element of the integer
    member array". The other two arrays hold ``0.0`` / ``""`` / ``0`` at that index; a message
    whose arrays have another length, or a non-zero (non-empty) value where its member has another
    type, is a ``ValueError``. An array may be given empty when no member has its type (it is then
    filled), so ``Message("relays", (2, 2, 2), int_members=(1, 0, 1))`` is complete.

    Attributes
    ----------
    name : str
        The packet label.
    data_types : tuple of int
        Which array each packet position goes to (0 = float, 1 = string, 2 = int).
    float_members : tuple of float
        Member *i* at index *i* where ``data_types[i]`` is 0, else 0.0.
    string_members : tuple of str
        Member *i* at index *i* where ``data_types[i]`` is 1, else "".
    int_members : tuple of int
        Member *i* at index *i* where ``data_types[i]`` is 2, else 0.
    stamp : float
        The header time (seconds, host clock at receipt; 0.0 when not stamped).
    number_members : int
        The member count (-1: not set; the length of ``data_types``).

    Examples
    --------
    >>> m = Message.from_values(Declaration("mixed", (0, 1, 2, 1)), [2.5, "a", 7, "b"])
    >>> m.float_members, m.string_members, m.int_members
    ((2.5, 0.0, 0.0, 0.0), ('', 'a', '', 'b'), (0, 0, 7, 0))
    >>> m.values()
    [2.5, 'a', 7, 'b']
    """

    name: str
    data_types: tuple[int, ...]
    float_members: tuple[float, ...] = ()
    string_members: tuple[str, ...] = ()
    int_members: tuple[int, ...] = ()
    stamp: float = 0.0
    number_members: int = field(default=-1)

    def __post_init__(self) -> None:
        types = tuple(self.data_types)
        object.__setattr__(self, "data_types", types)
        if self.number_members == -1:
            object.__setattr__(self, "number_members", len(types))
        n = self.number_members
        if n != len(types):
            raise ValueError(f"{self.name}: number_members is {n} but data_types has {len(types)} entries")
        if any(t not in TYPE_NAMES for t in types):
            raise ValueError(f"{self.name}: data_types must be 0 (float), 1 (string) or 2 (int), got {list(types)}")
        for code, attr in enumerate(_ARRAYS):
            arr = tuple(getattr(self, attr))
            if not arr and code not in types:
                arr = (_FILLERS[code],) * n
            if len(arr) != n:
                raise ValueError(f"{self.name}: {attr} has {len(arr)} elements, number_members is {n} "
                                 "(every array holds one element per member)")
            for i, (v, t) in enumerate(zip(arr, types, strict=True)):
                if t != code and v != _FILLERS[code]:
                    raise ValueError(f"{self.name}: {attr}[{i}] is {v!r} but member {i} is {TYPE_NAMES[t]} "
                                     f"({attr} holds {_FILLERS[code]!r} there)")
            object.__setattr__(self, attr, arr)

    @classmethod
    def _laid_out(cls, name: str, data_types: tuple[int, ...], float_members: tuple[float, ...],
                  string_members: tuple[str, ...], int_members: tuple[int, ...], stamp: float) -> Message:
        """A message whose arrays are in the layout by construction (the parser's): no checks."""
        m = object.__new__(cls)
        for attr, value in (("name", name), ("data_types", data_types), ("float_members", float_members),
                            ("string_members", string_members), ("int_members", int_members),
                            ("stamp", stamp), ("number_members", len(data_types))):
            object.__setattr__(m, attr, value)
        return m

    def values(self) -> list[float | str | int]:
        """The members in packet order."""
        arrays: tuple[tuple, ...] = (self.float_members, self.string_members, self.int_members)
        return [arrays[t][i] for i, t in enumerate(self.data_types)]

    def to_dict(self) -> dict:
        """The full Fig. 4.12 layout (what the Zenoh and ROS 2 topics carry, as JSON).

        Returns
        -------
        dict
            Keys ``stamp``, ``name``, ``number_members``, ``data_types``, ``float_members``,
            ``string_members`` and ``int_members``.
        """
        return {
            "stamp": self.stamp,
            "name": self.name,
            "number_members": self.number_members,
            "data_types": list(self.data_types),
            "float_members": list(self.float_members),
            "string_members": list(self.string_members),
            "int_members": list(self.int_members),
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> Message:
        """The inverse of :meth:`to_dict` (``ValueError`` when the arrays do not fit ``data_types``)."""
        return cls(
            name=str(d["name"]),
            data_types=tuple(int(t) for t in d["data_types"]),
            float_members=tuple(float(x) for x in d.get("float_members", ())),
            string_members=tuple(str(x) for x in d.get("string_members", ())),
            int_members=tuple(int(x) for x in d.get("int_members", ())),
            stamp=float(d.get("stamp", 0.0)),
            number_members=int(d.get("number_members", -1)),
        )

    @classmethod
    def from_values(cls, decl: Declaration, values: Sequence, *, stamp: float = 0.0) -> Message:
        """Build a message from values in packet order (checked with :func:`coerce_values`)."""
        vals = coerce_values(decl, values)
        types = decl.data_types
        return cls(  # coerce_values gives a float, str or int by the member's type code
            name=decl.name,
            data_types=types,
            float_members=tuple(cast(float, v) if t == FLOAT else 0.0 for v, t in zip(vals, types, strict=True)),
            string_members=tuple(cast(str, v) if t == STRING else "" for v, t in zip(vals, types, strict=True)),
            int_members=tuple(cast(int, v) if t == INT else 0 for v, t in zip(vals, types, strict=True)),
            stamp=stamp,
        )


def escape(text: str) -> str:
    r"""Escape a string field of a packet.

    ``\`` -> ``\\``, ``,`` -> ``\c``, ``&`` -> ``\a``, LF -> ``\n``, CR -> ``\r``,
    TAB -> ``\t``.

    Parameters
    ----------
    text : str
        The field's value.

    Returns
    -------
    str
        The escaped text.

    Raises
    ------
    ValueError
        For other control characters, which cannot be carried.
    """
    out = _NEEDS_ESCAPE_RE.sub(lambda m: _ESCAPES[m.group(0)], text)
    if _CONTROL_RE.search(out):
        raise ValueError("string fields cannot carry control characters other than TAB, CR, LF")
    return out


def unescape(text: str) -> str:
    """Inverse of :func:`escape`.

    Parameters
    ----------
    text : str
        An escaped string field.

    Returns
    -------
    str
        The original text.

    Raises
    ------
    MalformedPacket
        On a bad or dangling escape.
    """
    if "\\" not in text:
        return text

    def sub(m: re.Match) -> str:
        try:
            return _UNESCAPES[m.group(1)]
        except KeyError:
            raise MalformedPacket("bad-escape", f"\\{m.group(1)}") from None

    return _ESCAPE_RE.sub(sub, text)


def format_float(x: float) -> str:
    """Shortest round-trip decimal of a finite float (``repr``), matching the float field grammar."""
    if not math.isfinite(x):
        raise ValueError(f"float fields must be finite, got {x!r}")
    return repr(float(x))


def _shown(v: object) -> str:
    """``repr(v)`` cut to 40 characters (an int too long for ``repr`` is described by its size)."""
    if isinstance(v, int) and v.bit_length() > 128:
        return f"<an integer of about {int(v.bit_length() * 0.30103) + 1} digits>"
    text = repr(v)
    return text if len(text) <= 40 else text[:40] + "..."


def coerce_values(decl: Declaration, values: Sequence) -> list[float | str | int]:
    """Check and convert values (Python objects or their text) against a declaration.

    Text is read with the packet grammar, so ``"1.5"`` is a valid float and ``"1.5"`` is not an int.
    Raises ``ValueError`` naming the member on a count or type mismatch.
    """
    if len(values) != decl.number_members:
        raise ValueError(f"{decl.name} takes {decl.number_members} values, got {len(values)}")
    out: list[float | str | int] = []
    for i, (v, t) in enumerate(zip(values, decl.data_types, strict=True)):
        where = f"{decl.name} member {i} ({TYPE_NAMES[t]})"
        if t == STRING:
            if not isinstance(v, str):
                raise ValueError(f"{where}: expected a string, got {_shown(v)}")
            escape(v)  # raises on uncarryable characters
            out.append(v)
        elif t == INT:
            if isinstance(v, str):
                if not _INT_RE.match(v):
                    raise ValueError(f"{where}: not an integer: {_shown(v)}")
                if len(v.lstrip("+-").lstrip("0")) > 10:  # past int32 (and maybe past int()'s digit limit)
                    raise ValueError(f"{where}: {_shown(v)} is outside the 32-bit range")
                v = int(v)
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{where}: expected an integer, got {_shown(v)}")
            if not INT_MIN <= v <= INT_MAX:
                raise ValueError(f"{where}: {_shown(v)} is outside the 32-bit range")
            out.append(v)
        else:
            if isinstance(v, str):
                if not _FLOAT_RE.match(v):
                    raise ValueError(f"{where}: not a number: {_shown(v)}")
            elif isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"{where}: expected a number, got {_shown(v)}")
            try:
                x = float(v)
            except OverflowError:
                x = math.inf
            if not math.isfinite(x):
                raise ValueError(f"{where}: must be a finite float, got {_shown(v)}")
            out.append(x)
    return out


def encode(decl: Declaration, values: Sequence) -> bytes:
    r"""Encode values in packet order as ``&name,v1,...\n``.

    Parameters
    ----------
    decl : Declaration
        The packet's declaration (name and member types).
    values : sequence
        One value per member, in packet order.

    Returns
    -------
    bytes
        The UTF-8 packet, at most :data:`MAX_PACKET` bytes.

    Raises
    ------
    ValueError
        When the values do not fit the declaration or the packet is too long.
    """
    vals = coerce_values(decl, values)
    parts = [decl.name]
    for v, t in zip(vals, decl.data_types, strict=True):
        parts.append(escape(cast(str, v)) if t == STRING else format_float(cast(float, v)) if t == FLOAT else str(v))
    packet = ("&" + ",".join(parts) + "\n").encode("utf-8")
    if len(packet) > MAX_PACKET:
        raise ValueError(f"{decl.name}: packet is {len(packet)} bytes, the maximum is {MAX_PACKET}")
    return packet


def encode_message(decl: Declaration, message: Message) -> bytes:
    """Encode a :class:`Message` whose name and types match ``decl``."""
    if message.name != decl.name or tuple(message.data_types) != decl.data_types:
        raise ValueError(f"message {message.name!r} does not match declaration {decl.name!r}")
    return encode(decl, message.values())


def parse_packet(body: bytes, declarations: Mapping[str, Declaration], *, stamp: float = 0.0) -> Message:
    """Parse one packet (Alg. 4.6, after framing) into a :class:`Message`.

    Parameters
    ----------
    body : bytes
        The bytes between ``&`` and ``\\n``; a trailing ``\\r`` is dropped. A leading ``&`` and a
        trailing ``\\n`` are tolerated, so a whole packet may be passed too.
    declarations : mapping of str to Declaration
        The labels this side accepts (peripherals on the host, controls on the MCU).
    stamp : float, default 0.0
        The header time to give the message (seconds, host clock at receipt).

    Returns
    -------
    Message
        The packet's members, member *i* at index *i* of its type's array (Fig. 4.12).

    Raises
    ------
    MalformedPacket
        With reason ``overlong``, ``utf8``, ``control-char``, ``unknown-label``, ``field-count``,
        ``bad-float``, ``bad-int``, ``int-range`` or ``bad-escape``.
    """
    if body[:1] == b"&":
        body = body[1:]
    if body[-1:] == b"\n":
        body = body[:-1]
    if body[-1:] == b"\r":
        body = body[:-1]
    if len(body) + 2 > MAX_PACKET:
        raise MalformedPacket("overlong", f"{len(body) + 2} bytes > {MAX_PACKET}")
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MalformedPacket("utf8", str(exc.reason)) from None
    if _CONTROL_RE.search(text):
        raise MalformedPacket("control-char", "raw control character inside a packet")
    label, *fields = text.split(",")
    decl = declarations.get(label)
    if decl is None:
        raise MalformedPacket("unknown-label", repr(label[:40]))
    if len(fields) != decl.number_members:
        raise MalformedPacket("field-count", f"{label}: {len(fields)} fields, declared {decl.number_members}")
    n = decl.number_members
    floats: list[float] = [0.0] * n
    strings: list[str] = [""] * n
    ints: list[int] = [0] * n
    for i, (f, t) in enumerate(zip(fields, decl.data_types, strict=True)):
        if t == FLOAT:
            if not _FLOAT_RE.match(f):
                raise MalformedPacket("bad-float", f"{label} member {i}: {f[:40]!r}")
            x = float(f)
            if not math.isfinite(x):
                raise MalformedPacket("bad-float", f"{label} member {i}: overflows")
            floats[i] = x
        elif t == INT:
            if not _INT_RE.match(f):
                raise MalformedPacket("bad-int", f"{label} member {i}: {f[:40]!r}")
            v = int(f)
            if not INT_MIN <= v <= INT_MAX:
                raise MalformedPacket("int-range", f"{label} member {i}: {f[:40]}")
            ints[i] = v
        else:
            strings[i] = unescape(f)
    return Message._laid_out(label, decl.data_types, tuple(floats), tuple(strings), tuple(ints), stamp)


@dataclass(frozen=True)
class Malformed:
    """A packet the stream skipped: the short reason code and (at most :data:`MAX_PACKET`) raw bytes."""

    reason: str
    raw: bytes = b""


class PacketStream:
    """Framing and parsing of a byte stream (Algorithm 4.6) with bounded memory.

    Bytes before a ``&`` are skipped (``skipped_bytes``); a packet runs to the next ``\\n``. A raw
    ``&`` inside a packet means the packet was cut short: it is counted malformed (``truncated``) and
    a new packet starts there. A packet that reaches :data:`MAX_PACKET` bytes without ``\\n`` is
    counted malformed (``overlong``) and the stream resynchronises at the next ``&``. The buffer never
    holds more than :data:`MAX_PACKET` bytes whatever is fed.

    Parameters
    ----------
    declarations : iterable of Declaration
        The labels this side accepts.
    """

    def __init__(self, declarations: Iterable[Declaration]):
        self.declarations = {d.name: d for d in declarations}
        self._buf = bytearray()
        self._in_packet = False
        self.packets = 0
        self.malformed = 0
        self.skipped_bytes = 0
        self.reasons: dict[str, int] = {}

    @property
    def pending(self) -> int:
        """Bytes of an unfinished packet held (always <= MAX_PACKET)."""
        return len(self._buf)

    def _bad(self, reason: str, raw: bytes, out: list) -> None:
        self.malformed += 1
        self.reasons[reason] = self.reasons.get(reason, 0) + 1
        out.append(Malformed(reason, raw[:MAX_PACKET]))

    def reset(self) -> list[Malformed]:
        """Drop an unfinished packet (e.g. on disconnect); it counts as malformed (``interrupted``)."""
        out: list = []
        if self._in_packet:
            self._bad("interrupted", bytes(self._buf), out)
        self._buf.clear()
        self._in_packet = False
        return out

    def feed(self, data: bytes, *, stamp: float = 0.0) -> list[Message | Malformed]:
        """Consume bytes; return the messages and malformed packets completed by them, in order."""
        out: list[Message | Malformed] = []
        buf = self._buf
        i, n = 0, len(data)
        while i < n:
            if not self._in_packet:
                j = data.find(b"&", i)
                if j < 0:
                    self.skipped_bytes += n - i
                    break
                self.skipped_bytes += j - i
                self._in_packet = True
                buf.clear()
                buf.append(START)
                i = j + 1
                continue
            k_eol = data.find(b"\n", i)
            k_amp = data.find(b"&", i)
            k = k_eol if k_amp < 0 or (0 <= k_eol < k_amp) else k_amp
            end = n if k < 0 else k
            room = MAX_PACKET - len(buf)  # bytes that may still join, the EOL included
            if (end - i) + 1 > room:
                # overlong: the packet would pass MAX_PACKET bytes before it ends
                buf.extend(data[i : i + room])
                self._bad("overlong", bytes(buf), out)
                buf.clear()
                self._in_packet = False
                i += room
                continue
            buf.extend(data[i:end])
            if k < 0:
                break
            if k == k_amp:
                self._bad("truncated", bytes(buf), out)
                buf.clear()
                buf.append(START)
                i = k + 1
                continue
            raw = bytes(buf)
            buf.clear()
            self._in_packet = False
            i = k + 1
            try:
                msg = parse_packet(raw[1:], self.declarations, stamp=stamp)
            except MalformedPacket as exc:
                self._bad(exc.reason, raw + b"\n", out)
            else:
                self.packets += 1
                out.append(msg)
        return out
