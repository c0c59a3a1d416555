r"""Reading YAML 1.2 and JSON safely into plain Python values (no validation of meaning here).

Both readers detect duplicate keys, mark non-finite numbers (``NaN``, ``.inf``, and integers or
decimals past the floating-point range, which are infinite: the validator refuses them where a finite
number is needed) and keep enough provenance for the validator to name the place of a problem. Text
that is not valid Unicode (a lone surrogate such as ``"\ud800"``) is refused here, at its line or key
path. YAML is composed (never constructed by the library) so that tags are resolved by the YAML 1.2
core schema only, ids keep their source text (``no``, ``1``) and alias expansion is bounded (alias
bombs are refused, not expanded). The YAML parser is pure Python (tens of microseconds per YAML
event), so its work is capped too: at most :data:`MAX_YAML_EVENTS` events, and optionally a deadline
(the console's), checked as the parse goes, so an overlong parse stops itself.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from typing import Any

from vaplan.errors import TaskFormatError

__all__ = ["MAX_FILE_BYTES", "MAX_YAML_BYTES", "MAX_YAML_EVENTS", "read_document", "parse_text", "Raw", "Dup",
           "NonFinite"]

#: Largest task file accepted, in bytes (JSON). YAML is parsed by a pure-Python composer and is
#: limited to :data:`MAX_YAML_BYTES`.
MAX_FILE_BYTES = 1 << 30  # 1 GiB
MAX_YAML_BYTES = 64 << 20  # 64 MiB
#: Most YAML events (scalars, collection starts and ends) one document may have: about 4 MiB of task
#: file, a minute of parsing. Bigger tasks belong in JSON (parsed by C code, and by the fast reader).
MAX_YAML_EVENTS = 1_000_000
#: Alias expansion budget: nodes reached through aliases may add at most this many values on top
#: of the document's own nodes.
ALIAS_BUDGET = 100_000


class Raw(str):
    """A scalar kept with its YAML source text: ``str(x)`` is the text, ``x.value`` the typed value."""

    __slots__ = ("value", "tag", "line")

    value: Any
    tag: str
    line: int | None

    def __new__(cls, text: str, value: Any, tag: str, line: int | None):
        s = super().__new__(cls, text)
        s.value, s.tag, s.line = value, tag, line
        return s


@dataclass(frozen=True, slots=True)
class Dup:
    """Marker for a mapping that repeated a key (the validator reports it at its path)."""

    key: str
    line: int | None
    value: dict


@dataclass(frozen=True, slots=True)
class NonFinite:
    """Marker for a JSON literal that is not a finite number: ``NaN``, ``Infinity``, or an integer
    past Python's digit limit (``value`` is then +-inf)."""

    text: str
    value: float = field(default=math.nan)


#: Lone (unpaired) UTF-16 surrogates: not Unicode text, cannot be written as UTF-8.
_SURROGATE = re.compile(r"[\ud800-\udfff]")
#: A JSON escape that may produce one.
_SURROGATE_ESCAPE = re.compile(r"\\u[dD][89a-fA-F]")


def _not_text(value: str) -> str | None:
    """Why ``value`` is not valid Unicode text (``None`` when it is)."""
    m = _SURROGATE.search(value)
    return None if m is None else f"not valid Unicode text (a lone surrogate {ascii(m.group())[1:-1]})"


def read_document(path: str | os.PathLike, *, source: str | None = None) -> Any:
    """Read a task document from ``path`` (``.json`` as JSON, anything else as YAML 1.2)."""
    path = os.fspath(path)
    source = source or path
    from vaplan._files import read_regular

    is_json = path.lower().endswith(".json")
    limit = MAX_FILE_BYTES if is_json else MAX_YAML_BYTES
    # a regular file only (not /dev/zero, a FIFO, a link to them), read with a hard cap
    data = read_regular(path, limit=limit, source=source, what="JSON file" if is_json else "YAML file",
                        error=TaskFormatError)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise TaskFormatError(f"not valid UTF-8 (byte {exc.start})", source=source) from None
    return parse_json(text, source) if is_json else parse_yaml(text, source)


def parse_text(text: str, *, source: str, fmt: str, deadline: float | None = None) -> Any:
    """Parse a document held in memory (``fmt`` is ``"json"`` or ``"yaml"``); a YAML parse still
    running at ``deadline`` (a :func:`time.monotonic` time) stops with an error."""
    limit = MAX_FILE_BYTES if fmt == "json" else MAX_YAML_BYTES
    if len(text) > limit:
        raise TaskFormatError(f"document is over the {limit >> 20} MiB limit", source=source)
    return parse_json(text, source) if fmt == "json" else parse_yaml(text, source, deadline=deadline)


# -- JSON ------------------------------------------------------------------------------------------
def _pairs_hook(pairs):
    d = dict(pairs)
    if len(d) != len(pairs):
        seen = set()
        for k, _ in pairs:
            if k in seen:
                return Dup(k, None, d)
            seen.add(k)
    return d


def _constant(text: str) -> NonFinite:
    return NonFinite(text, math.nan if text == "NaN" else -math.inf if text.startswith("-") else math.inf)


def _big_int(text: str) -> int | NonFinite:
    """A JSON integer; one past Python's digit limit for ``int(str)`` is infinite (far past the
    floating-point range anyway)."""
    try:
        return int(text)
    except ValueError:
        return NonFinite(text, -math.inf if text.startswith("-") else math.inf)


def parse_json(text: str, source: str) -> Any:
    try:
        try:
            doc = json.loads(text, object_pairs_hook=_pairs_hook, parse_constant=_constant)
        except ValueError as exc:
            if isinstance(exc, json.JSONDecodeError) or "digits" not in str(exc):
                raise
            # an integer of thousands of digits: parse again, reading such integers as infinite
            doc = json.loads(text, object_pairs_hook=_pairs_hook, parse_constant=_constant, parse_int=_big_int)
    except json.JSONDecodeError as exc:
        raise TaskFormatError(f"invalid JSON: {exc.msg}", source=source, place=f"line {exc.lineno}") from None
    except RecursionError:
        raise TaskFormatError("JSON nested too deeply", source=source) from None
    except ValueError as exc:
        raise TaskFormatError(f"invalid JSON: {str(exc).split(';')[0]}", source=source) from None
    if _SURROGATE_ESCAPE.search(text) or _SURROGATE.search(text):
        _check_text(doc, source)
    return doc


def _check_text(doc: Any, source: str) -> None:
    """Refuse a string (key or value) of a parsed JSON document that is not valid Unicode text,
    naming its key path."""
    stack: list[tuple[Any, str]] = [(doc, "")]
    while stack:
        x, place = stack.pop()
        if isinstance(x, Dup):
            x = x.value
        if isinstance(x, str):
            why = _not_text(x)
            if why is not None:
                raise TaskFormatError(why, source=source, place=place or None)
        elif isinstance(x, dict):
            for k, v in reversed(x.items()):
                sub = f"{place}.{k}" if place else str(k)
                why = _not_text(k)
                if why is not None:
                    raise TaskFormatError(f"a key is {why}", source=source, place=ascii(sub)[1:-1])
                stack.append((v, sub))
        elif isinstance(x, list):
            stack.extend((v, f"{place}[{i}]") for i, v in reversed(list(enumerate(x))))


# -- YAML ------------------------------------------------------------------------------------------
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_BOOL = "tag:yaml.org,2002:bool"
_NULL = "tag:yaml.org,2002:null"
_STR = "tag:yaml.org,2002:str"
_MAP = "tag:yaml.org,2002:map"
_SEQ = "tag:yaml.org,2002:seq"


#: Decimal digits past which an integer is certainly beyond the floating-point range (1.8e308).
_FLOAT_DIGITS = 310


def _int_value(text: str) -> int | float | None:
    """The value of a YAML integer (decimal, ``0b`` binary, ``0o`` octal, ``0x`` hex, ``_``
    separators allowed); one past the floating-point range is +-inf, as such decimals are
    (``1e400``); ``None`` for a text with no digit at all (``_``), which is a string."""
    t = text.replace("_", "")
    sign = -1 if t.startswith("-") else 1
    t = t.lstrip("+-")
    base = {"0b": 2, "0o": 8, "0x": 16}.get(t[:2], 10)
    digits = t[2:] if base != 10 else t
    if not digits:
        return None
    digits = digits.lstrip("0") or "0"
    # a power-of-two base converts in linear time whatever the length; a decimal past the digit
    # limit of int() is refused by Python, and is past the float range long before
    if base == 10 and len(digits) > _FLOAT_DIGITS:
        return sign * math.inf
    v = sign * int(digits, base)
    try:
        float(v)
    except OverflowError:  # past the largest float
        return sign * math.inf
    return v


def _pair_surrogates(text: str, line: int) -> str:
    """``text`` with escaped surrogate pairs (``"\\ud83d\\ude00"``, as JSON writes them) joined into
    their character; a lone surrogate is refused."""
    try:
        return text.encode("utf-16-le", "surrogatepass").decode("utf-16-le")
    except UnicodeDecodeError:
        raise _YamlError(_not_text(text) or "not valid Unicode text", line) from None


#: Tags ruamel resolves that the YAML 1.2 core schema does not have: such plain scalars are text.
_TEXT_TAGS = ("tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:value")


def _scalar(node) -> Any:
    text, tag = node.value, node.tag
    line = node.start_mark.line + 1
    if tag == _INT:
        v = _int_value(text)
        if v is not None:
            return Raw(text, v, tag, line)
        tag = _STR
    elif tag == _FLOAT:
        t = text.lower()
        if t in (".nan", ".inf", "+.inf", "-.inf"):
            return Raw(text, float("nan") if "nan" in t else float(t.replace(".", "")), tag, line)
        try:
            return Raw(text, float(text.replace("_", "")), tag, line)
        except ValueError:  # ruamel's float pattern is wider than Python's (``._``): text
            tag = _STR
    if tag == _STR or tag in _TEXT_TAGS:
        if _SURROGATE.search(text):
            text = _pair_surrogates(text, line)
        return text
    if tag == _NULL:
        return Raw(text, None, tag, line)
    if tag == _BOOL:
        return Raw(text, text.lower() == "true", tag, line)
    raise _YamlError(f"unsupported tag {tag}", line)


class _YamlError(Exception):
    def __init__(self, message: str, line: int | None):
        super().__init__(message)
        self.line = line


_PARSER: Any = None


def _budget_parser():
    """ruamel's pure-Python parser counting the events it hands out: past the loader's event budget
    or its deadline the parse stops (:class:`_YamlError`), so no parse runs on unbounded."""
    global _PARSER
    if _PARSER is None:
        from ruamel.yaml.parser import Parser

        class BudgetParser(Parser):
            def get_event(self):
                b = self.loader.vaplan_budget  # [events left, the limit, deadline]
                b[0] -= 1
                if b[0] < 0 or (b[2] is not None and time.monotonic() > b[2]):  # ~0.1 % of an event's cost
                    event = self.peek_event()
                    line = event.start_mark.line + 1 if event is not None and event.start_mark else None
                    if b[0] < 0:
                        raise _YamlError(f"more than {b[1]:,} YAML events: too big to parse as YAML in "
                                         "reasonable time (write large tasks as JSON)", line)
                    raise _YamlError("YAML parse stopped at its deadline (the file is too big or too "
                                     "complex to parse in time)", line)
                return super().get_event()

        _PARSER = BudgetParser
    return _PARSER


#: Contexts whose start (not the place the parser gave up) is where the mistake is: a flow
#: collection or a quoted scalar never closed, a key never given its colon.
_START_CONTEXTS = ("while parsing a flow", "while scanning a quoted", "while scanning a simple key",
                   "while scanning a block scalar", "while scanning a plain scalar")


def _syntax_error(exc, source: str) -> TaskFormatError:
    """One line for a YAML syntax error, at the line of the mistake."""
    problem = (exc.problem or "").strip()
    context = (exc.context or "").strip()
    pm, cm = exc.problem_mark, exc.context_mark
    if cm is not None and context.startswith(_START_CONTEXTS) and (pm is None or cm.line < pm.line):
        where = f"; the parser gave up at line {pm.line + 1}" if pm is not None else ""
        return TaskFormatError(f"invalid YAML: {context} that starts here: {problem or 'not closed'}{where}",
                               source=source, place=f"line {cm.line + 1}")
    mark = pm or cm
    msg = problem or context or "invalid YAML"
    if context and problem and context.startswith("while parsing a flow"):
        msg = f"{context}: {problem}"
    return TaskFormatError(f"invalid YAML: {msg}", source=source,
                           place=f"line {mark.line + 1}" if mark is not None else None)


def parse_yaml(text: str, source: str, *, deadline: float | None = None,
               max_events: int | None = None) -> Any:
    """Compose a YAML 1.2 document into plain values (see the module docstring); at most
    ``max_events`` events (default :data:`MAX_YAML_EVENTS`), stopping at ``deadline``."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    yaml = YAML(typ="safe", pure=True)
    yaml.version = (1, 2)
    yaml.Parser = _budget_parser()
    limit = MAX_YAML_EVENTS if max_events is None else max_events
    yaml.vaplan_budget = [limit, limit, deadline]  # type: ignore[attr-defined]  # read by BudgetParser
    try:
        root = yaml.compose(text)
    except _YamlError as exc:
        raise TaskFormatError(str(exc), source=source, place=f"line {exc.line}" if exc.line else None) from None
    except MarkedYAMLError as exc:
        raise _syntax_error(exc, source) from None
    except YAMLError as exc:
        raise TaskFormatError(f"invalid YAML: {exc}".splitlines()[0], source=source) from None
    except RecursionError:
        raise TaskFormatError("YAML nested too deeply", source=source) from None
    if root is None:
        return None
    try:
        return _convert(root)
    except _YamlError as exc:
        raise TaskFormatError(str(exc), source=source, place=f"line {exc.line}" if exc.line else None) from None


def _convert(root) -> Any:
    """Build Python values from a composed YAML node tree, bounding alias expansion."""
    from ruamel.yaml.nodes import MappingNode, ScalarNode, SequenceNode

    # Count the document's distinct nodes (aliases point at already-seen node objects).
    distinct: set[int] = set()
    stack = [root]
    while stack:
        n = stack.pop()
        if id(n) in distinct:
            continue
        distinct.add(id(n))
        if isinstance(n, MappingNode):
            for k, v in n.value:
                stack.append(k)
                stack.append(v)
        elif isinstance(n, SequenceNode):
            stack.extend(n.value)
    budget = [len(distinct) + ALIAS_BUDGET]

    def build(n, depth=0):
        budget[0] -= 1
        if budget[0] < 0:
            raise _YamlError("too many values through aliases (alias bomb?)", n.start_mark.line + 1)
        if depth > 200:
            raise _YamlError("nested too deeply", n.start_mark.line + 1)
        if isinstance(n, ScalarNode):
            return _scalar(n)
        if isinstance(n, SequenceNode):
            if n.tag != _SEQ:
                raise _YamlError(f"unsupported tag {n.tag}", n.start_mark.line + 1)
            return [build(v, depth + 1) for v in n.value]
        if isinstance(n, MappingNode):
            if n.tag != _MAP:
                raise _YamlError(f"unsupported tag {n.tag}", n.start_mark.line + 1)
            out: dict = {}
            dup = None
            for kn, vn in n.value:
                if not isinstance(kn, ScalarNode):
                    raise _YamlError("mapping keys must be scalars", kn.start_mark.line + 1)
                if kn.tag == "tag:yaml.org,2002:merge":
                    raise _YamlError("merge keys (<<) are not supported", kn.start_mark.line + 1)
                k = _scalar(kn)
                if k in out and dup is None:
                    dup = (k, kn.start_mark.line + 1)
                out[k] = build(vn, depth + 1)
            if dup is not None:
                return Dup(dup[0], dup[1], out)
            return out
        raise _YamlError("unsupported YAML node", None)  # pragma: no cover

    return build(root)
