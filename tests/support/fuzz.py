"""Hostile task files for the loader's contract: every input is a success or one line per problem on
stderr with exit 2 -- never a traceback, never another exit code, never a control character.

:func:`task_files` is a hypothesis strategy of ``(bytes, suffix)``: random bytes, random text, random
JSON/YAML values, a valid task document with random edits (values replaced by hostile ones, keys
dropped or added), and valid YAML text with YAML syntax spliced in. :func:`check_file` runs
``vaplan check`` (and ``vaplan levels --json`` after a success) on one of them in-process and
raises ``AssertionError`` when the contract breaks. Used by ``tests/model/test_model_fuzz.py`` (a
few hundred inputs) and ``benchmarks/bench_fuzz.py`` (10,000).
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import re
import sys
import warnings
from typing import Any

from hypothesis import strategies as st

__all__ = ["VALID", "task_files", "check_file"]

#: A valid task using every feature of the format (groups, failure_to, a fixed step, annotations).
VALID: dict[str, Any] = {
    "format": "vaplan/1", "name": "fuzz", "units": "s", "start": "S",
    "subtasks": {"A": "locate", "B": "grasp"},
    "nodes": {
        "S": {"fixed": {"next": [{"to": "a", "p": 1}]}},
        "a": {"subtask": "A",
              "autonomous": {"cost": 2, "n": 12, "next": [{"to": "b", "p": 0.9, "p_ci": [0.8, 0.95]}],
                             "failure_cost": 10, "failure_to": "S"},
              "manual": {"cost": 5, "next": [{"to": "b", "p": 1}]}},
        "b": {"subtask": "B",
              "autonomous": {"cost": 1, "groups": [{"next": [{"to": "G", "p": 0.5}], "failure_cost": 3},
                                                    {"next": [{"to": "G", "p": 0.4}, {"to": "a", "p": 0.1}]}]},
              "manual": {"cost": 3, "next": [{"to": "G", "p": 1}], "x-note": {"rig": 3}}},
        "G": {"goal": True},
    },
}

_HOSTILE_NUMBERS = [0, -1, 1, 2, 1e-320, 1e308, 1.5, float("nan"), float("inf"), -float("inf"), 10**400,
                    -(10**400), 2**63, True, False]
_HOSTILE_TEXT = ["", " ", "S", "s", "G", "a", "no", "null", "~", "1", "0x1f", ".inf", "\x1b[2J", "a\nb",
                 "\u202e", "\ud800", "\udfff", "x" * 300, "<<", "*a", "&a", "!!python/object:os.system",
                 "{", "[", "'", '"', "\t", "%YAML 1.1"]
_YAML_SPLICES = ["&a ", "*a", "<<: *a\n", "!!python/object:os.system ", "{", "}", "[", "]", "- ", ": ", "\t",
                 "%YAML 1.1\n", "---\n", "...\n", "? ", "|\n", ">\n", "'", '"', "#", "@", "`", "!!binary ",
                 "\\ud800", '"\\ud800"', "0o" + "7" * 400, "9" * 5000, "\ufeff", "\x00", "\x1b"]

_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(), st.integers(min_value=-(10**5000), max_value=10**5000),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=30),
    st.sampled_from(_HOSTILE_NUMBERS), st.sampled_from(_HOSTILE_TEXT),
)
_values = st.recursive(_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.one_of(st.text(max_size=8), st.sampled_from(_HOSTILE_TEXT)),
                                                 inner, max_size=4)), max_leaves=12)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value inside ``doc`` (keys and list indices)."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _copy(doc: Any) -> Any:
    if isinstance(doc, dict):
        return {k: _copy(v) for k, v in doc.items()}
    if isinstance(doc, list):
        return [_copy(v) for v in doc]
    return doc


@st.composite
def _edited(draw) -> Any:
    """:data:`VALID` with one to four random edits."""
    doc = _copy(VALID)
    for _ in range(draw(st.integers(1, 4))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        action = draw(st.sampled_from(["replace", "replace", "drop", "add", "rename"]))
        if action == "replace":
            parent[key] = draw(_values)
        elif action == "drop":
            del parent[key]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.sampled_from(_HOSTILE_TEXT + ["cost", "next", "p", "to", "groups", "x-y"]))] = draw(_values)
        elif action == "add":
            parent.insert(key, draw(_values))
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(_HOSTILE_TEXT))] = parent.pop(key)
    return doc


@contextlib.contextmanager
def _any_digits():
    """Let integers of any length be written (Python refuses past 4,300 digits by default)."""
    old = sys.get_int_max_str_digits()
    sys.set_int_max_str_digits(0)
    try:
        yield
    finally:
        sys.set_int_max_str_digits(old)


def _json(doc: Any) -> bytes:
    with _any_digits():
        return json.dumps(doc).encode("utf-8", "surrogatepass")


def _ruamel_yaml(doc: Any) -> bytes:
    """``doc`` as ruamel writes it (slow: used for the small random values only)."""
    from ruamel.yaml import YAML

    y = YAML(typ="safe", pure=True)
    buf = io.StringIO()
    try:
        with _any_digits():
            y.dump(doc, buf)
    except Exception:  # noqa: BLE001 - a value ruamel cannot write: write its JSON form (also YAML)
        return _json(doc)
    return buf.getvalue().encode("utf-8", "surrogatepass")


_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")


def _flow(v: Any) -> str:
    """A scalar or an empty collection as YAML text: text plain when it has only safe characters
    (so ``no``, ``null``, ``true`` come out plain and YAML 1.2 decides what they are), else quoted."""
    if isinstance(v, dict | list):
        return "{}" if isinstance(v, dict) else "[]"
    if v is None or isinstance(v, bool):
        return {None: "null", True: "true", False: "false"}[v]
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return ".nan" if v != v else ".inf" if v == float("inf") else "-.inf" if v == -float("inf") else repr(v)
    text = str(v)
    return text if _PLAIN.fullmatch(text) else json.dumps(text)


def _block(v: Any, depth: int) -> list[str]:
    pad = "  " * depth
    out = []
    if isinstance(v, dict) and v:
        for k, x in v.items():
            if isinstance(x, dict | list) and x:
                out += [f"{pad}{_flow(k)}:", *_block(x, depth + 1)]
            else:
                out.append(f"{pad}{_flow(k)}: {_flow(x)}")
    elif isinstance(v, list) and v:
        for x in v:
            out += [f"{pad}-", *_block(x, depth + 1)] if isinstance(x, dict | list) and x else [f"{pad}- {_flow(x)}"]
    else:
        out.append(pad + _flow(v))
    return out


def _yaml(doc: Any) -> bytes:
    """``doc`` as block-style YAML (a small writer: ruamel's takes ~0.1 s per task document)."""
    with _any_digits():
        text = "\n".join(_block(doc, 0)) + "\n"
    return text.encode("utf-8", "surrogatepass")


@functools.cache
def _valid_yaml() -> str:
    return _ruamel_yaml(VALID).decode("utf-8")


@st.composite
def _spliced(draw) -> bytes:
    """Valid YAML text with YAML syntax spliced in at random places."""
    text = _valid_yaml()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(text)))
        text = text[:i] + draw(st.sampled_from(_YAML_SPLICES)) + text[i:]
    return text.encode("utf-8", "surrogatepass")


def task_files() -> st.SearchStrategy[tuple[bytes, str]]:
    """``(file bytes, ".yaml" or ".json")``: hostile task files of every kind (module docstring)."""
    suffix = st.sampled_from([".yaml", ".json"])
    docs = st.one_of(_edited(), _edited(), _edited(), _values)
    return st.one_of(
        st.tuples(st.binary(max_size=400), suffix),
        st.tuples(st.text(max_size=400).map(lambda t: t.encode("utf-8")), suffix),
        st.tuples(docs.map(_json), st.just(".json")),
        st.tuples(docs.map(_yaml), st.just(".yaml")),
        st.tuples(_values.map(_ruamel_yaml), st.just(".yaml")),
        st.tuples(docs.map(_json), st.just(".yaml")),  # JSON is YAML too
        st.tuples(_spliced(), st.just(".yaml")),
    )


_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u2028\u2029\u202a-\u202e\u2066-\u2069]")
_COUNT = re.compile(r"^vaplan: error: .*: \d+ problems( \(the first \d+ shown\))?$")


def _run(argv: list[str]) -> tuple[int, str, str]:
    """``vaplan.cli.main(argv)`` with its output captured and RuntimeWarnings (numbers escaping
    the checks) raised."""
    from vaplan import cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.filterwarnings("error", category=RuntimeWarning)
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


def check_file(data: bytes, suffix: str, directory: str | os.PathLike) -> int:
    """Run ``vaplan check`` on ``data`` (and ``levels --json`` after a success); return its exit code.

    Raises ``AssertionError`` when the contract breaks: an exit code other than 0 or 2, an exit 2
    whose stderr is not one ``vaplan: error:`` line per problem (and the count line when there are
    several), a control character in any output, or stdout that is not JSON after ``--json``. Any
    exception escaping the CLI propagates: it is a bug.
    """
    path = os.path.join(os.fspath(directory), "fuzz" + suffix)
    with open(path, "wb") as fh:
        fh.write(data)
    code, out, err = _run(["check", path])
    _assert_contract(code, out, err, data)
    if code == 0:
        lv, out, err = _run(["levels", path, "--json"])
        _assert_contract(lv, out, err, data)
        if lv == 0:
            json.loads(out, parse_constant=lambda c: (_ for _ in ()).throw(AssertionError(f"{c} in JSON")))
    return code


def _assert_contract(code: int, out: str, err: str, data: bytes) -> None:
    assert code in (0, 2), f"exit {code} for {data[:200]!r}: {err[-2000:]}"
    lines = [ln for ln in err.splitlines() if not ln.startswith("warning: ")]
    for ln in err.splitlines() + out.splitlines():
        assert not _CONTROL.search(ln), f"control character in output for {data[:200]!r}: {ln!r}"
    if code == 0:
        assert not lines, f"stray stderr for {data[:200]!r}: {err}"
        return
    assert lines and all(ln.startswith("vaplan: error: ") for ln in lines), f"for {data[:200]!r}: {err}"
    assert len(lines) == 1 or _COUNT.match(lines[-1]), f"several lines but no count for {data[:200]!r}: {err}"
