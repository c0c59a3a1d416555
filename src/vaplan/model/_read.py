"""Reading YAML 1.2 and JSON safely into plain Python values (no validation of meaning here).

Both readers detect duplicate keys, reject non-finite numbers and keep enough provenance for the
validator to name the place of a problem. YAML is composed (never constructed by the library) so that
tags are resolved by the YAML 1.2 core schema only, ids keep their source text (``no``, ``1``) and alias
expansion is bounded (alias bombs are refused, not expanded).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

from vaplan.errors import TaskFormatError

__all__ = ["MAX_FILE_BYTES", "read_document", "Raw", "Dup", "NonFinite"]

#: Largest task file accepted, in bytes (JSON). YAML is parsed by a pure-Python composer and is
#: limited to :data:`MAX_YAML_BYTES`.
MAX_FILE_BYTES = 1 << 30  # 1 GiB
MAX_YAML_BYTES = 64 << 20  # 64 MiB
#: Alias expansion budget: nodes reached through aliases may add at most this many values on top
#: of the document's own nodes.
ALIAS_BUDGET = 100_000


class Raw(str):
    """A scalar kept with its YAML source text: ``str(x)`` is the text, ``x.value`` the typed value."""

    __slots__ = ("value", "tag", "line")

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
    """Marker for a NaN/Infinity literal in JSON."""

    text: str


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


def parse_text(text: str, *, source: str, fmt: str) -> Any:
    """Parse a document held in memory (``fmt`` is ``"json"`` or ``"yaml"``)."""
    limit = MAX_FILE_BYTES if fmt == "json" else MAX_YAML_BYTES
    if len(text) > limit:
        raise TaskFormatError(f"document is over the {limit >> 20} MiB limit", source=source)
    return parse_json(text, source) if fmt == "json" else parse_yaml(text, source)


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


def parse_json(text: str, source: str) -> Any:
    try:
        return json.loads(text, object_pairs_hook=_pairs_hook, parse_constant=NonFinite)
    except json.JSONDecodeError as exc:
        raise TaskFormatError(f"invalid JSON: {exc.msg}", source=source, place=f"line {exc.lineno}") from None
    except RecursionError:
        raise TaskFormatError("JSON nested too deeply", source=source) from None
    except ValueError as exc:  # e.g. an integer of thousands of digits
        raise TaskFormatError(f"invalid JSON: {str(exc).split(';')[0]}", source=source) from None


# -- YAML ------------------------------------------------------------------------------------------
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_BOOL = "tag:yaml.org,2002:bool"
_NULL = "tag:yaml.org,2002:null"
_STR = "tag:yaml.org,2002:str"
_MAP = "tag:yaml.org,2002:map"
_SEQ = "tag:yaml.org,2002:seq"


def _scalar(node) -> Any:
    text, tag = node.value, node.tag
    line = node.start_mark.line + 1
    if tag == _STR:
        return text
    if tag == _NULL:
        return Raw(text, None, tag, line)
    if tag == _BOOL:
        return Raw(text, text.lower() == "true", tag, line)
    if tag == _INT:
        t = text.replace("_", "")
        sign = -1 if t.startswith("-") else 1
        t = t.lstrip("+-")
        if t.startswith("0o"):
            v = int(t[2:], 8)
        elif t.startswith("0x"):
            v = int(t[2:], 16)
        else:
            v = int(t, 10)
        return Raw(text, sign * v, tag, line)
    if tag == _FLOAT:
        t = text.lower()
        if t in (".nan", ".inf", "+.inf", "-.inf"):
            return Raw(text, float("nan") if "nan" in t else float(t.replace(".", "")), tag, line)
        return Raw(text, float(text.replace("_", "")), tag, line)
    raise _YamlError(f"unsupported tag {tag}", line)


class _YamlError(Exception):
    def __init__(self, message: str, line: int | None):
        super().__init__(message)
        self.line = line


def parse_yaml(text: str, source: str) -> Any:
    from ruamel.yaml import YAML
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    yaml = YAML(typ="safe", pure=True)
    yaml.version = (1, 2)
    try:
        root = yaml.compose(text)
    except MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        place = f"line {mark.line + 1}" if mark is not None else None
        msg = (exc.problem or exc.context or "invalid YAML").strip()
        raise TaskFormatError(f"invalid YAML: {msg}", source=source, place=place) from None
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
