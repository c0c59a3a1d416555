"""Validation of a parsed ``vaplan/1`` document into a frozen :class:`~vaplan.model.Task`.

Validation happens once, here; everything downstream trusts the model. Every error names the file and
the key path (``nodes.grasp.autonomous.next[1].p: must be in (0, 1], got 1.2``). The allowed keys of
each object are data (:data:`SCHEMA`), so the checks and the format reference share one table.

Validation goes on after a problem: each key, node, mode and outcome is checked on its own, so one
run finds every broken place of a file (the part a problem is in is skipped; parts depending on a
broken one, e.g. the nodes' subtasks when ``subtasks`` is not a mapping, are not checked). The error
raised stands for all of them (:attr:`vaplan.errors.VaplanError.problems`, in document order).
Suggestions for a misspelt name ignore case (``failure_to: s`` -> ``'S'``).
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import replace
from types import MappingProxyType
from typing import Any, NoReturn

from vaplan._checks import did_you_mean
from vaplan.errors import TaskFormatError, VaplanWarning
from vaplan.model._read import Dup, NonFinite, Raw
from vaplan.model._task import (
    AUTONOMOUS,
    DEFAULT_MODES,
    FIXED,
    MANUAL,
    PROB_TOL,
    Context,
    Group,
    Mode,
    Node,
    Outcome,
    Task,
)

__all__ = ["SCHEMA", "ANNOTATIONS", "FORMAT", "PROB_TOL", "validate"]

FORMAT = "vaplan/1"

#: Keys each object may carry (besides annotations).
SCHEMA: dict[str, tuple[str, ...]] = {
    "task": ("format", "name", "units", "modes", "contexts", "start", "subtasks", "nodes"),
    "node": ("goal", "fixed", "subtask", AUTONOMOUS, MANUAL),
    "mode": ("cost", "next", "failure_cost", "failure_to", "groups"),
    "group": ("next", "failure_cost", "failure_to"),
    "outcome": ("to", "p", "cost"),
    "context": ("p", "changes"),
}

#: The node keys a mode name must not be (``modes:``); a mode name is an identifier.
NODE_KEYWORDS = ("goal", "fixed", "subtask", "note")
MODE_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

#: Standard annotations: optional, validated, ignored by the planners. They may appear on a mode,
#: a group or an outcome (and ``note`` anywhere). Any key starting with ``x-`` is a free-form
#: annotation allowed on every object (task, node, mode, group, outcome) and kept verbatim.
ANNOTATIONS: dict[str, str] = {
    "n": "count",  # number of observed executions (int >= 0)
    "p_ci": "interval",  # credible interval of p, [low, high] within [0, 1]
    "cost_ci": "interval",  # interval of the cost, [low, high], low <= high, >= 0
    "failure_cost_ci": "interval",
    "observed": "bool",  # False when a fitting tool kept the skeleton's value
    "source": "text",  # where the numbers came from ("measured", "skeleton", ...)
    "note": "text",
}


class _V:
    def __init__(self, source: str | None):
        self.source = source
        self.problems: list[TaskFormatError] = []
        self.count = 0

    def fail(self, place: str, msg: str) -> NoReturn:
        raise TaskFormatError(msg, source=self.source, place=place or None)

    def note(self, exc: TaskFormatError) -> None:
        """Record a problem and go on (:meth:`raise_problems` raises them all at the end)."""
        self.count += 1
        if len(self.problems) < 100:
            self.problems.append(exc)

    def error(self, place: str, msg: str) -> None:
        self.note(TaskFormatError(msg, source=self.source, place=place or None))

    def raise_problems(self) -> None:
        if self.count == 1:
            raise self.problems[0]
        if self.count:
            raise TaskFormatError.several(self.problems, self.count)

    # -- primitive checks --------------------------------------------------------------------
    def mapping(self, x: Any, place: str) -> dict:
        if isinstance(x, Dup):  # reported, then checked as written (the last value of the key)
            where = f" (line {x.line})" if x.line else ""
            self.error(_join(place, _cut(str(x.key), 100)), f"duplicate key{where}")
            x = x.value
        if not isinstance(x, dict):
            self.fail(place, f"must be a mapping, got {_kind(x)}")
        return x

    def seq(self, x: Any, place: str) -> list:
        if not isinstance(x, list):
            self.fail(place, f"must be a list, got {_kind(x)}")
        return x

    def number(self, x: Any, place: str, *, lo: float = 0.0, lo_open: bool = False, hi: float | None = None) -> float:
        v = _num(x)
        if v is None:
            self.fail(place, f"must be a number, got {_kind(x)}")
        assert v is not None
        if not math.isfinite(v):
            self.fail(place, f"must be a finite number, got {_show(x)}")
        if (v < lo) or (lo_open and v == lo) or (hi is not None and v > hi):
            rng = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
            self.fail(place, f"must be {rng}, got {_show(x)}")
        return float(v)

    def ident(self, x: Any, place: str) -> str:
        if isinstance(x, Raw):
            if x.tag.endswith(("bool", "null")):
                self.fail(place, f"an id must not be a {'boolean' if x.tag.endswith('bool') else 'null'}, got {str(x)!r}")
            return str(x)
        if isinstance(x, bool) or x is None:
            self.fail(place, f"an id must not be a {'boolean' if isinstance(x, bool) else 'null'}, got {x!r}")
        if isinstance(x, int):
            return str(x)
        if isinstance(x, str):
            if not x:
                self.fail(place, "an id must not be empty")
            return str(x)
        self.fail(place, f"an id must be a string, got {_kind(x)}")
        raise AssertionError  # unreachable

    def text(self, x: Any, place: str) -> str:
        if isinstance(x, Raw):
            if x.tag.endswith(("int", "float")):
                return str(x)
            self.fail(place, f"must be a string, got {_kind(x)}")
        if not isinstance(x, str):
            self.fail(place, f"must be a string, got {_kind(x)}")
        return str(x)

    def keys(self, d: dict, kind: str, place: str, allowed: tuple[str, ...] | None = None,
             modes: tuple[str, ...] = ()) -> dict[str, Any]:
        """Check a mapping's keys against :data:`SCHEMA` (or ``allowed``; each unknown key or bad
        annotation is a problem of its own); return its annotations. With ``modes`` (a node of a
        file that declares its own), an unknown key is an undeclared mode."""
        allowed = SCHEMA[kind] if allowed is None else allowed
        extra_ok = ANNOTATIONS if kind in ("mode", "group", "outcome") else {"note": "text"}
        notes: dict[str, Any] = {}
        for k, v in d.items():
            try:
                key = self.ident(k, _join(place, _cut(str(k), 100))) if not isinstance(k, str) or isinstance(k, Raw) else k
                if key in allowed:
                    continue
                if key.startswith("x-"):
                    notes[key] = _plain(v)
                    continue
                if key in extra_ok:
                    notes[key] = self.annotation(v, extra_ok[key], _join(place, key))
                    continue
                if modes:
                    self.fail(_join(place, _cut(key, 100)),
                              f"undeclared mode (modes: {', '.join(modes)}){did_you_mean(key, [*allowed, *extra_ok])}")
                self.fail(_join(place, _cut(key, 100)), f"unknown key{did_you_mean(key, [*allowed, *extra_ok])}")
            except TaskFormatError as exc:
                self.note(exc)
        return notes

    def annotation(self, v: Any, kind: str, place: str) -> Any:
        if kind == "count":
            n = _num(v)
            if n is None or isinstance(_unraw(v), float) or n < 0 or isinstance(_unraw(v), bool):
                self.fail(place, f"must be an integer >= 0, got {_show(v)}")
            return int(n)
        if kind == "interval":
            seq = self.seq(v, place)
            if len(seq) != 2:
                self.fail(place, f"must be [low, high], got {len(seq)} values")
            lo = self.number(seq[0], f"{place}[0]")
            hi = self.number(seq[1], f"{place}[1]")
            if hi < lo:
                self.fail(place, f"low must be <= high, got [{lo:g}, {hi:g}]")
            return (lo, hi)
        if kind == "bool":
            b = _unraw(v)
            if not isinstance(b, bool):
                self.fail(place, f"must be true or false, got {_show(v)}")
            return b
        return self.text(v, place)


def _unraw(x):
    return x.value if isinstance(x, Raw) else x


def _num(x) -> float | None:
    """The value of a number literal (NaN or +-inf for JSON's NaN/Infinity and integers past the
    float range), else ``None``."""
    if isinstance(x, NonFinite):
        return x.value
    if isinstance(x, Raw):
        x = x.value if x.tag.endswith(("int", "float")) else None
    elif isinstance(x, str):
        return None
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None
    try:
        return float(x)
    except OverflowError:  # an integer past the largest float
        return math.inf if x > 0 else -math.inf


def _cut(text: str, limit: int = 40) -> str:
    """``text`` cut to ``limit`` characters (a 5,000-digit literal is not echoed whole)."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


def _plain(v):
    if isinstance(v, Raw):
        return v.value
    if isinstance(v, Dup):
        return _plain(v.value)
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_plain(x) for x in v]
    if isinstance(v, NonFinite):
        return v.text
    return v


def _kind(x) -> str:
    if isinstance(x, Raw):
        return {"bool": "a boolean", "null": "null", "int": "an integer", "float": "a number"}.get(
            x.tag.rsplit(":", 1)[-1], "a value"
        ) + f" ({_cut(str(x))!r})"
    if isinstance(x, Dup) or isinstance(x, dict):
        return "a mapping"
    if isinstance(x, list):
        return "a list"
    if isinstance(x, bool):
        return f"a boolean ({str(x).lower()})"
    if x is None:
        return "null"
    if isinstance(x, str):
        return f"a string ({_cut(x)!r})"
    if isinstance(x, NonFinite):
        return _cut(x.text)
    return type(x).__name__


def _show(x) -> str:
    """A value as the file wrote it, cut to 40 characters."""
    if isinstance(x, Raw):
        return _cut(str(x))
    if isinstance(x, NonFinite):
        return _cut(x.text)
    if isinstance(x, float):
        return f"{x:g}"
    if isinstance(x, str):
        return repr(_cut(x))
    return _cut(str(x))


def _join(place: str, key: str) -> str:
    return f"{place}.{key}" if place else key


# -- the document ----------------------------------------------------------------------------------
def validate(doc: Any, *, source: str | None = "<task>", warn: bool = True) -> Task:
    """Validate a parsed document and build the frozen task (the ``vaplan/1`` rules).

    Raises :class:`~vaplan.errors.TaskFormatError` standing for every problem found (see the
    module docstring).
    """
    v = _V(source)
    top = v.mapping(doc, "") if doc is not None else v.fail("", "empty document")
    notes = v.keys(top, "task", "")
    if "format" in top:
        fmt = top["format"]
        if str(fmt) != FORMAT or not isinstance(fmt, str) or (isinstance(fmt, Raw) and not fmt.tag.endswith("str")):
            v.error("format", f"must be {FORMAT!r}, got {_show(fmt)}")
    for req in ("name", "start", "subtasks", "nodes"):
        if req not in top:
            v.error(req, "required key is missing")
    name = _try(v, lambda: v.text(top["name"], "name")) if "name" in top else None
    units = None
    if "units" in top and _unraw(top["units"]) is not None:
        units = _try(v, lambda: v.text(top["units"], "units"))
    subtasks = _subtasks(v, top["subtasks"]) if "subtasks" in top else None
    modes = _modes(v, top["modes"]) if "modes" in top else None
    mode_names = tuple(modes) if modes else (MANUAL, AUTONOMOUS)
    if "modes" in top and modes is None:
        mode_names = ()  # broken modes (reported): each node's identifier keys taken as its modes
    nodes: dict[str, Node] = {}
    known: set[str] = set()
    raw_nodes = _try(v, lambda: v.mapping(top["nodes"], "nodes")) if "nodes" in top else None
    if raw_nodes is not None:
        if not raw_nodes:
            v.error("nodes", "must declare at least one node")
        ids = [_try(v, lambda k=k: v.ident(k, f"nodes.{_cut(str(k), 100)}")) for k in raw_nodes]
        known = {i for i in ids if i is not None}
        for nid, raw in zip(ids, raw_nodes.values(), strict=True):
            if nid is None:
                continue
            node = _try(v, lambda nid=nid, raw=raw: _node(v, nid, raw, known, subtasks, mode_names,
                                                          "modes" in top))
            if node is not None:
                nodes[nid] = node
    start = _try(v, lambda: v.ident(top["start"], "start")) if "start" in top else None
    if start is not None and raw_nodes is not None and start not in known:
        v.error("start", f"{_cut(start)!r} is not a node{did_you_mean(start, known)}")
    v.raise_problems()
    assert name is not None and start is not None and subtasks is not None
    task = Task(
        name=name,
        start=start,
        subtasks=MappingProxyType(subtasks),
        nodes=MappingProxyType(nodes),
        units=units,
        source=source,
        annotations=MappingProxyType(notes) if notes else MappingProxyType({}),
        modes=MappingProxyType(modes) if modes else DEFAULT_MODES,
    )
    if "contexts" in top:
        contexts = _contexts(v, top["contexts"], task)
        v.raise_problems()
        task = replace(task, contexts=MappingProxyType(contexts))
    if warn:
        for msg in lint(task):
            warnings.warn(f"{source}: {msg}", VaplanWarning, stacklevel=3)
    return task


def _try(v: _V, check):
    """``check()``, or ``None`` after recording the problem it raised."""
    try:
        return check()
    except TaskFormatError as exc:
        v.note(exc)
        return None


def _subtasks(v: _V, raw: Any) -> dict[str, str] | None:
    """The ``subtasks`` mapping (``None`` when it is not one: the nodes' subtasks go unchecked)."""
    d = _try(v, lambda: v.mapping(raw, "subtasks"))
    if d is None:
        return None
    subtasks: dict[str, str] = {}
    for k, desc in d.items():
        sid = _try(v, lambda k=k: v.ident(k, f"subtasks.{_cut(str(k), 100)}"))
        if sid is None:
            continue
        text = "" if _unraw(desc) is None else _try(v, lambda sid=sid, desc=desc: v.text(desc, f"subtasks.{_cut(sid, 100)}"))
        subtasks[sid] = text or ""
    return subtasks


def lint(task: Task) -> list[str]:
    """Non-fatal findings: unreachable nodes, declared-but-unused subtasks.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    list of str
        One message per finding (empty when there is none).
    """
    return list(task.cached("lint", lambda: _lint(task)))  # a task read by the fast readers: from its arrays


def _lint(task: Task) -> list[str]:
    out = []
    reach = task.reachable()
    unreachable = [n for n in task.nodes if n not in reach]
    if unreachable:
        out.append(f"nodes: unreachable from start: {', '.join(unreachable)}")
    used = {n.subtask for n in task.nodes.values()}
    unused = [s for s in task.subtasks if s not in used]
    if unused:
        out.append(f"subtasks: declared but not used by any node: {', '.join(unused)}")
    return out


def _node(v: _V, nid: str, raw: Any, known: set[str], subtasks: dict[str, str] | None,
          mode_names: tuple[str, ...] = (MANUAL, AUTONOMOUS), declared: bool = False) -> Node:
    place = f"nodes.{_cut(nid, 100)}"
    d = v.mapping(raw, place)
    if not mode_names:
        mode_names = tuple(str(k) for k in d if isinstance(k, str) and MODE_NAME.match(str(k))
                           and str(k) not in (*NODE_KEYWORDS, FIXED))
    notes = v.keys(d, "node", place, allowed=("goal", "fixed", "subtask", *mode_names),
                   modes=mode_names if declared else ())
    has = {k for k in ("goal", "fixed", "subtask", *mode_names) if k in d}
    if "goal" in has:
        if has - {"goal"}:
            v.fail(place, f"a goal node must not also have {', '.join(sorted(has - {'goal'}))}")
        g = d["goal"]
        if _unraw(g) is not True:
            v.fail(f"{place}.goal", f"must be true, got {_show(g)}")
        return Node(nid, "goal", annotations=MappingProxyType(notes))
    if "fixed" in has:
        if has - {"fixed"}:
            v.fail(place, f"a fixed node must not also have {', '.join(sorted(has - {'fixed'}))}")
        m = _mode(v, d["fixed"], f"{place}.fixed", known)
        return Node(nid, "fixed", modes=MappingProxyType({FIXED: m}), annotations=MappingProxyType(notes))
    if not has:
        v.fail(place, "a node must be a goal ({goal: true}), a fixed step ({fixed: ...}) or assignable ({subtask: ..., autonomous/manual: ...})")
    if "subtask" not in has:
        v.fail(f"{place}.subtask", "required key is missing (an assignable node names its subtask)")
    sid = _try(v, lambda: v.ident(d["subtask"], f"{place}.subtask"))
    if sid is not None and subtasks is not None and sid not in subtasks:
        v.error(f"{place}.subtask", f"unknown subtask {_cut(sid)!r}{did_you_mean(sid, subtasks)}")
    modes = {}
    if set(mode_names) == {AUTONOMOUS, MANUAL}:
        order: tuple[str, ...] = (AUTONOMOUS, MANUAL)
    else:  # as the node writes them
        pos = {str(k): i for i, k in enumerate(d)}
        order = tuple(sorted((m for m in mode_names if m in pos), key=pos.__getitem__))
    for mname in order:
        if mname in d:
            m = _try(v, lambda mname=mname: _mode(v, d[mname], f"{place}.{mname}", known))
            if m is not None:
                modes[mname] = m
    if not (has & set(mode_names)):
        named = (AUTONOMOUS, MANUAL) if set(mode_names) == {AUTONOMOUS, MANUAL} else mode_names
        v.fail(place, f"an assignable node needs at least one of {', '.join(named)}")
    return Node(nid, "assignable", subtask=sid or "", modes=MappingProxyType(modes), annotations=MappingProxyType(notes))


def _modes(v: _V, raw: Any) -> dict[str, float] | None:
    """The ``modes`` mapping: name -> autonomy degree in [0, 1] (``None`` when it is broken)."""
    d = _try(v, lambda: v.mapping(raw, "modes"))
    if d is None:
        return None
    if not d:
        v.error("modes", "must declare at least one mode")
        return None
    out: dict[str, float] = {}
    for k, deg in d.items():
        place = f"modes.{_cut(str(k), 100)}"
        name = _try(v, lambda k=k, place=place: v.ident(k, place))
        if name is None:
            continue
        if not MODE_NAME.match(name):
            v.error(place, "a mode name must be an identifier (letters, digits, _; not starting with a digit)")
            continue
        if name in NODE_KEYWORDS or name == FIXED:
            v.error(place, f"{name!r} is a node keyword, not a mode name")
            continue
        got = _try(v, lambda deg=deg, place=place: v.number(deg, place, hi=1.0))
        if got is not None:
            out[name] = got
    return out if len(out) == len(d) else None


def _contexts(v: _V, raw: Any, task: Task) -> dict[str, Context]:
    """The ``contexts`` mapping: name -> ``{p, changes: {PARAMETER_PATH: value}}``, the ``p``
    summing to 1 and each change a parameter path of the task with a valid value."""
    from vaplan.errors import PlanError

    d = _try(v, lambda: v.mapping(raw, "contexts"))
    if d is None:
        return {}
    if not d:
        v.error("contexts", "must declare at least one context")
    out: dict[str, Context] = {}
    total = 0.0
    for k, c in d.items():
        place = f"contexts.{_cut(str(k), 100)}"
        name = _try(v, lambda k=k, place=place: v.ident(k, place))
        body = _try(v, lambda c=c, place=place: v.mapping(c, place)) if name is not None else None
        if body is None:
            continue
        v.keys(body, "context", place)
        if "p" not in body:
            v.error(f"{place}.p", "required key is missing")
            continue
        p = _try(v, lambda body=body, place=place: v.number(body["p"], f"{place}.p", hi=1.0))
        changes: dict[str, float] = {}
        if "changes" in body:
            ch = _try(v, lambda body=body, place=place: v.mapping(body["changes"], f"{place}.changes"))
            for path, val in (ch or {}).items():
                at = f"{place}.changes.{_cut(str(path), 100)}"
                x = _try(v, lambda val=val, at=at: v.number(val, at, lo=-math.inf))
                if x is None:
                    continue
                try:
                    task.with_values({str(path): x})
                except PlanError as exc:
                    msg = str(exc)
                    v.error(at, msg.split(": ", 1)[1] if msg.startswith(f"{path}: ") else msg)
                    continue
                changes[str(path)] = x
        if p is not None:
            total += p
            out[name] = Context(p, MappingProxyType(changes))
    if out and len(out) == len(d) and abs(total - 1.0) > PROB_TOL:
        v.error("contexts", f"the contexts' p sum to {total:.12g}, not 1")
    for name, ctx in out.items():  # the changes together (several p of one group may move at once)
        try:
            task.with_values(ctx.changes)
        except PlanError as exc:
            v.error(f"contexts.{_cut(name, 100)}.changes", str(exc))
    return out


def _number(v: _V, d: dict, key: str, place: str) -> float:
    """``d[key]`` as a cost (>= 0, default 0); a bad one is recorded and read as 0."""
    if key not in d:
        return 0.0
    got = _try(v, lambda: v.number(d[key], f"{place}.{key}"))
    return 0.0 if got is None else got


def _mode(v: _V, raw: Any, place: str, known: set[str]) -> Mode:
    d = v.mapping(raw, place)
    notes = v.keys(d, "mode", place)
    cost = _number(v, d, "cost", place)
    if ("next" in d) == ("groups" in d):
        v.fail(place, "a mode needs exactly one of next, groups")
    if "groups" in d:
        for key in ("failure_cost", "failure_to"):
            if key in d:
                v.error(f"{place}.{key}", f"not allowed beside groups; put {key} inside each group")
        seq = v.seq(d["groups"], f"{place}.groups")
        if not seq:
            v.fail(f"{place}.groups", "must not be empty")
        groups = [_try(v, lambda i=i, g=g: _group(v, g, f"{place}.groups[{i}]", known)) for i, g in enumerate(seq)]
        return Mode(cost, tuple(g for g in groups if g is not None), grouped=True, annotations=MappingProxyType(notes))
    fc = _number(v, d, "failure_cost", place)
    outs = _outcomes(v, d["next"], place, known)
    fto = _try(v, lambda: _failure_to(v, d, place, known))
    group_notes = {k: notes.pop(k) for k in ("failure_cost_ci",) if k in notes}
    return Mode(cost, (Group(outs, fc, fto, MappingProxyType(group_notes)),), grouped=False,
                annotations=MappingProxyType(notes))


def _group(v: _V, raw: Any, place: str, known: set[str]) -> Group:
    d = v.mapping(raw, place)
    notes = v.keys(d, "group", place)
    if "next" not in d:
        v.fail(f"{place}.next", "required key is missing")
    fc = _number(v, d, "failure_cost", place)
    outs = _outcomes(v, d["next"], place, known)
    return Group(outs, fc, _try(v, lambda: _failure_to(v, d, place, known)), MappingProxyType(notes))


def _failure_to(v: _V, d: dict, place: str, known: set[str]) -> str | None:
    """The node a group's failure mass continues at (``None``: failure ends the task)."""
    if "failure_to" not in d:
        return None
    to = v.ident(d["failure_to"], f"{place}.failure_to")
    if to not in known:
        v.fail(f"{place}.failure_to", f"unknown node {_cut(to)!r}{did_you_mean(to, known)}")
    return to


def _outcomes(v: _V, raw: Any, place: str, known: set[str]) -> tuple[Outcome, ...]:
    seq = v.seq(raw, f"{place}.next")
    outs = []
    total = 0.0
    for i, r in enumerate(seq):
        try:
            out = _outcome(v, r, f"{place}.next[{i}]", known)
        except TaskFormatError as exc:
            v.note(exc)
            continue
        total += out.p
        outs.append(out)
    if total > 1 + PROB_TOL:
        v.fail(f"{place}.next", f"probabilities sum to {total:.12g}, over 1")
    return tuple(outs)


def _outcome(v: _V, raw: Any, place: str, known: set[str]) -> Outcome:
    d = v.mapping(raw, place)
    notes = v.keys(d, "outcome", place)
    for req in ("to", "p"):
        if req not in d:
            v.fail(f"{place}.{req}", "required key is missing")
    to = v.ident(d["to"], f"{place}.to")
    if to not in known:
        v.error(f"{place}.to", f"unknown node {_cut(to)!r}{did_you_mean(to, known)}")
    p = v.number(d["p"], f"{place}.p", lo=0.0, lo_open=True, hi=1.0)
    c = _number(v, d, "cost", place)
    return Outcome(to, p, c, MappingProxyType(notes))
