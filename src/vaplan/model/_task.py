"""The frozen task-graph model (thesis Ch. 3: the process graph T_G with modules and outcome groups)."""

from __future__ import annotations

import re
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

__all__ = [
    "AUTONOMOUS",
    "MANUAL",
    "FIXED",
    "EMPTY",
    "Outcome",
    "Group",
    "Mode",
    "Node",
    "Task",
    "Context",
    "DEFAULT_MODES",
    "check_parameter",
]

AUTONOMOUS = "autonomous"
MANUAL = "manual"
FIXED = "fixed"

EMPTY: Mapping[str, Any] = MappingProxyType({})

#: The modes of a file without ``modes:``: name -> autonomy degree, in tie order.
DEFAULT_MODES: Mapping[str, float] = MappingProxyType({MANUAL: 0.0, AUTONOMOUS: 1.0})

#: How far a group's probabilities may sum over 1, and the missing mass that counts as none:
#: ``p`` that sum to 1 in decimal may sum to ``1 - 1.1e-16`` in binary, which is not a failure.
PROB_TOL = 1e-9


def missing_mass(psum: float) -> float:
    """A group's failure mass ``1 - sum(p)``: ``0`` when it is at most :data:`PROB_TOL` (rounding).

    >>> missing_mass(0.355647 + 0.361069 + 0.283284), missing_mass(0.9)
    (0.0, 0.09999999999999998)
    """
    m = 1.0 - psum
    return m if m > PROB_TOL else 0.0


def check_parameter(path: str, field: str, value: Any) -> float:
    """``value`` as a float if it may be the parameter at ``path``, else :class:`~vaplan.errors.PlanError`.

    The range rules of a parameter (:meth:`Task.with_values`, the online planner's updates): every
    value finite, a probability (``field == "p"``) in ``(0, 1]``, any other field (a cost, a
    failure cost) ``>= 0``. The message starts with ``path``.

    Parameters
    ----------
    path : str
        The parameter's key path (``nodes.n1.autonomous.next[0].p``), named in the message.
    field : str
        ``"p"`` for an outcome probability; any other name is a cost.
    value : float
        The new value.

    Examples
    --------
    >>> check_parameter("nodes.a.manual.cost", "cost", 2)
    2.0
    >>> check_parameter("nodes.a.manual.next[0].p", "p", 1.2)
    Traceback (most recent call last):
    ...
    vaplan.errors.PlanError: nodes.a.manual.next[0].p: must be in (0, 1], got 1.2
    """
    from vaplan.errors import PlanError

    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise PlanError(f"{path}: must be a finite number, got {value}")
    if field == "p" and not 0.0 < value <= 1.0:
        raise PlanError(f"{path}: must be in (0, 1], got {value:g}")
    if field != "p" and value < 0:
        raise PlanError(f"{path}: must be >= 0, got {value:g}")
    return value


def _empty() -> Mapping[str, Any]:
    return EMPTY


def frozen_map(d: Mapping | None) -> Mapping:
    """A read-only view of a fresh copy of ``d``."""
    return MappingProxyType(dict(d)) if d else EMPTY


@dataclass(frozen=True, slots=True)
class Outcome:
    """One transition of an outcome group: reach ``to`` with probability ``p``, paying ``cost``.

    Attributes
    ----------
    to : str
        The successor node's id.
    p : float
        The outcome's probability, in (0, 1].
    cost : float
        The outcome's own cost, paid on taking it.
    annotations : Mapping
        Extra keys of the file (``x-...``, fit annotations), carried through unchanged.
    """

    to: str
    p: float
    cost: float = 0.0
    annotations: Mapping[str, Any] = field(default_factory=_empty)


@dataclass(frozen=True, slots=True)
class Group:
    """An outcome group: outcomes whose missing mass ``1 - sum(p)`` fails at ``failure_cost``
    (a mass of at most :data:`PROB_TOL` is rounding, not a failure).

    Without ``failure_to`` a failure ends the task (an abort that costs ``failure_cost``); with it,
    the failure mass pays ``failure_cost`` (the recovery itself) and then continues at the node
    ``failure_to`` (for a restart, the start node).

    Attributes
    ----------
    outcomes : tuple of Outcome
        The group's outcomes.
    failure_cost : float
        The cost of the failure mass ``1 - sum(p)``.
    failure_to : str or None
        Where a failure continues (None: it ends the task).
    annotations : Mapping
        Extra keys of the file (``x-...``, fit annotations), carried through unchanged.
    """

    outcomes: tuple[Outcome, ...]
    failure_cost: float = 0.0
    failure_to: str | None = None
    annotations: Mapping[str, Any] = field(default_factory=_empty)

    @property
    def success_probability(self) -> float:
        return min(1.0, sum(o.p for o in self.outcomes))

    @property
    def failure_probability(self) -> float:
        return missing_mass(sum(o.p for o in self.outcomes))


@dataclass(frozen=True, slots=True)
class Mode:
    """A module (autonomous, manual or a fixed step): its cost mu and its outcome groups.

    ``grouped`` records how the file wrote it: ``False`` for a single ``next:`` group (Model III),
    ``True`` for ``groups:`` (Models I and II, the cheapest group taken).

    Attributes
    ----------
    cost : float
        The module's cost mu.
    groups : tuple of Group
        Its outcome groups (one for Model III).
    grouped : bool
        Whether the file wrote ``groups:`` (Models I and II).
    annotations : Mapping
        Extra keys of the file (``x-...``, fit annotations), carried through unchanged.
    """

    cost: float
    groups: tuple[Group, ...]
    grouped: bool = False
    annotations: Mapping[str, Any] = field(default_factory=_empty)

    def targets(self) -> Iterator[str]:
        """Every node a group of this mode may continue at: outcome targets, then ``failure_to``."""
        for g in self.groups:
            for o in g.outcomes:
                yield o.to
            if g.failure_to is not None:
                yield g.failure_to


@dataclass(frozen=True, slots=True)
class Context:
    """One scene of a task's ``contexts:``: its probability and the parameters it changes.

    Attributes
    ----------
    p : float
        The probability of the scene, in [0, 1] (a task's contexts sum to 1).
    changes : Mapping of str to float
        Parameter path (:meth:`Task.parameters`) -> its value in this scene.
    """

    p: float
    changes: Mapping[str, float] = field(default_factory=_empty)


@dataclass(frozen=True, slots=True)
class Node:
    """A node of the task graph: a goal, a fixed step, or an assignable subtask node.

    Attributes
    ----------
    id : str
        The node's id.
    kind : {"goal", "fixed", "assignable"}
        What the node is.
    subtask : str or None
        The subtask an assignable node belongs to.
    modes : Mapping of str to Mode
        The modes an assignable node offers (of the task's :attr:`Task.modes`; by default
        ``autonomous`` and ``manual``), ``fixed`` (a fixed step); empty for a goal.
    annotations : Mapping
        Extra keys of the file (``x-...``, fit annotations), carried through unchanged.
    """

    id: str
    kind: str  # "goal" | "fixed" | "assignable"
    subtask: str | None = None
    modes: Mapping[str, Mode] = field(default_factory=_empty)  # offered modes (assignable) or "fixed"
    annotations: Mapping[str, Any] = field(default_factory=_empty)

    @property
    def is_goal(self) -> bool:
        return self.kind == "goal"

    @property
    def switchable(self) -> bool:
        """Whether a plan can choose here: an assignable node offering both ``autonomous`` and
        ``manual`` (in a task with other :attr:`Task.modes`, :attr:`Task.switchable` says which
        subtasks ``--autonomous`` switches)."""
        return AUTONOMOUS in self.modes and MANUAL in self.modes

    def mode_for(self, autonomous: bool) -> Mode | None:
        """The mode a plan uses here: the plan's choice if offered, else the only one."""
        if self.kind == "goal":
            return None
        if self.kind == "fixed":
            return self.modes[FIXED]
        want = AUTONOMOUS if autonomous else MANUAL
        if want in self.modes:
            return self.modes[want]
        return next(iter(self.modes.values()))

    def successors(self) -> list[str]:
        seen: dict[str, None] = {}
        for m in self.modes.values():
            for t in m.targets():
                seen.setdefault(t)
        return list(seen)


_PATH_RE = re.compile(
    r"^nodes\.(?P<node>.+)\.(?P<mode>[A-Za-z_][A-Za-z0-9_]*)"
    r"(?:\.groups\[(?P<group>\d+)\])?"
    r"(?:\.next\[(?P<outcome>\d+)\])?"
    r"\.(?P<field>cost|p|failure_cost)$"
)


@dataclass(frozen=True, slots=True)
class Task:
    """An immutable task graph in the ``vaplan/1`` format.

    ``subtasks`` and ``nodes`` keep declaration order (the planners' tie-break order).
    Derived structure (topological order, switchable subtasks, ...) is computed once and cached.

    Attributes
    ----------
    name : str
        The task's name.
    start : str
        The start node's id.
    subtasks : Mapping of str to str
        Subtask id -> description.
    nodes : Mapping of str to Node
        Node id -> node, in declaration order.
    units : str or None
        The cost units (e.g. ``s``).
    source : str or None
        Where the task was read from (error messages name it).
    annotations : Mapping
        Extra keys of the file (``x-...``, fit annotations), carried through unchanged.
    modes : Mapping of str to float
        Mode name -> autonomy degree in [0, 1], in declaration (tie) order; by default
        ``{manual: 0, autonomous: 1}`` (:data:`DEFAULT_MODES`).
    contexts : Mapping of str to Context
        The file's ``contexts:`` (scenes with their probabilities and parameter changes), empty
        when it has none.
    """

    name: str
    start: str
    subtasks: Mapping[str, str]
    nodes: Mapping[str, Node]
    units: str | None = None
    source: str | None = None
    annotations: Mapping[str, Any] = field(default_factory=_empty)
    modes: Mapping[str, float] = field(default_factory=lambda: DEFAULT_MODES)
    contexts: Mapping[str, Context] = field(default_factory=_empty)
    # values derived from the task, by key (see :meth:`cached`); a ``replace`` copy starts empty
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False, hash=False)

    def __reduce__(self):
        # as arrays (:func:`vaplan.model._arrays.reduce_task`): the read-only mappings do not pickle,
        # and a million small objects would pickle slowly; a task with modes or contexts of its own
        # as its document
        if self.multimode or self.contexts:
            from vaplan.model._modes import reduce_as_document

            return reduce_as_document(self)
        from vaplan.model._arrays import reduce_task

        return reduce_task(self)

    # -- derived structure -------------------------------------------------------------------
    def cached(self, key: Hashable, compute: Callable[[], Any] | None = None) -> Any:
        """A value derived from the task, computed once and kept with it (the task is immutable, so
        it never goes stale; a copy made by :meth:`with_values` or ``dataclasses.replace`` starts
        without).

        Parameters
        ----------
        key : hashable
            The value's name, e.g. ``"compiled"`` (the engine's arrays); packages name theirs.
        compute : callable, optional
            Called without arguments when the value is not kept yet; its result is kept. Without it,
            a missing value is ``None``.

        Returns
        -------
        object
            The kept value.

        Examples
        --------
        >>> from vaplan.testing import toy_task
        >>> task = toy_task()
        >>> task.cached("n_modes", lambda: sum(len(n.modes) for n in task.nodes.values()))
        5
        >>> task.cached("n_modes")
        5
        """
        try:
            return self._cache[key]
        except KeyError:
            pass
        derived = getattr(self.nodes, "_derived", None)  # the fast JSON reader's lazy nodes
        value = derived(key) if derived is not None else None
        if value is None:
            if compute is None:
                return None
            value = compute()
        self._cache[key] = value
        return value

    def _cached(self, key: str, fn):
        return self.cached(key, fn)

    @property
    def multimode(self) -> bool:
        """Whether the task declares modes other than ``{manual: 0, autonomous: 1}``."""
        return dict(self.modes) != dict(DEFAULT_MODES)

    @property
    def two_mode(self) -> Task:
        """The task as ``--autonomous`` plans it: each assignable node's ``manual`` the mode it runs
        when its subtask is at the lowest degree, its ``autonomous`` the mode at the highest
        (:func:`vaplan.model.two_mode_view`); the task itself when it has the default modes."""
        if not self.multimode:
            return self
        from vaplan.model._modes import two_mode_view

        return self.cached("two_mode", lambda: two_mode_view(self))

    @property
    def switchable(self) -> tuple[str, ...]:
        """Subtasks with at least one node offering both modes, in declaration order (the K of Alg. 3.1).

        With other :attr:`modes`, the subtasks whose lowest- and highest-degree plans differ at some
        node (what ``--autonomous`` switches; :func:`vaplan.model.choices` lists every choice)."""
        if self.multimode:
            return self.two_mode.switchable

        def compute():
            used = {n.subtask for n in self.nodes.values() if n.switchable}
            return tuple(s for s in self.subtasks if s in used)

        return self._cached("switchable", compute)

    @property
    def fixed_subtasks(self) -> Mapping[str, str]:
        """Non-switchable subtasks used by some node -> ``autonomous`` | ``manual`` | ``mixed``."""
        if self.multimode:
            return self.two_mode.fixed_subtasks

        def compute():
            sw = set(self.switchable)
            kinds: dict[str, set[str]] = {}
            for n in self.nodes.values():
                if n.subtask is not None and n.subtask not in sw:
                    kinds.setdefault(n.subtask, set()).update(n.modes)
            out = {}
            for s in self.subtasks:
                if s in kinds:
                    k = kinds[s]
                    out[s] = next(iter(k)) if len(k) == 1 else "mixed"
            return MappingProxyType(out)

        return self._cached("fixed_subtasks", compute)

    @property
    def nodes_of(self) -> Mapping[str, tuple[str, ...]]:
        """Subtask id -> the ids of the nodes it labels, in declaration order."""

        def compute():
            out: dict[str, list[str]] = {s: [] for s in self.subtasks}
            for n in self.nodes.values():
                if n.subtask is not None:
                    out[n.subtask].append(n.id)
            return MappingProxyType({k: tuple(v) for k, v in out.items()})

        return self._cached("nodes_of", compute)

    @property
    def topological_order(self) -> tuple[str, ...]:
        """Node ids with every node before its successors.

        On a graph with loops this is the reverse depth-first post-order: every node comes before its
        successors except along the loops' back edges."""
        return self._ordered()[0]

    @property
    def cyclic(self) -> bool:
        """Whether the graph has a loop: an outcome or a ``failure_to`` back to the node itself or to a
        node before it in :attr:`topological_order`. This is the one
        definition of a loop in vaplan (the engine's compiled arrays take it from here)."""
        return self._ordered()[1]

    def _ordered(self) -> tuple[tuple[str, ...], bool]:
        cyclic = self._cache.get("cyclic")
        topo = self.cached("topo")
        if topo is not None and cyclic is not None:
            return topo, cyclic
        order, found = _topological_order(self.nodes)
        self._cache.setdefault("topo", tuple(order))
        self._cache.setdefault("cyclic", found)
        return self._cache["topo"], self._cache["cyclic"]

    @property
    def continues_after_failure(self) -> bool:
        """Whether some group names a ``failure_to`` (its failure goes on there rather than ending the
        task)."""

        def compute():
            return any(g.failure_to is not None for n in self.nodes.values() for m in n.modes.values()
                       for g in m.groups)

        return self.cached("continues_after_failure", compute)

    @property
    def goals(self) -> tuple[str, ...]:
        """The goal nodes' ids, in declaration order."""
        return self._cached("goals", lambda: tuple(n.id for n in self.nodes.values() if n.is_goal))

    def reachable(self) -> set[str]:
        """Ids of the nodes reachable from ``start`` through any mode."""

        def compute():
            seen = {self.start}
            stack = [self.start]
            while stack:
                for t in self.nodes[stack.pop()].successors():
                    if t not in seen:
                        seen.add(t)
                        stack.append(t)
            return frozenset(seen)

        return set(self._cached("reachable", compute))

    @property
    def total_cost(self) -> float:
        """The sum of every cost in the task (module, outcome and failure costs): an acyclic task's
        expected costs are at most this, so a finite total means no E overflows to infinity."""

        def compute():
            total = 0.0
            for n in self.nodes.values():
                for m in n.modes.values():
                    total += m.cost
                    for g in m.groups:
                        total += g.failure_cost
                        for o in g.outcomes:
                            total += o.cost
            return total

        return self._cached("total_cost", compute)

    # -- parameters by key path ----------------------------------------------------------------
    def parameters(self) -> Iterator[tuple[str, float]]:
        """Every numeric module parameter as ``(key path, value)``: each mode cost, outcome p and
        cost, and failure cost, named as the error messages name them."""
        for n in self.nodes.values():
            for mname, m in n.modes.items():
                base = f"nodes.{n.id}.{mname}"
                yield f"{base}.cost", m.cost
                for gi, g in enumerate(m.groups):
                    gbase = f"{base}.groups[{gi}]" if m.grouped else base
                    for oi, o in enumerate(g.outcomes):
                        yield f"{gbase}.next[{oi}].p", o.p
                        yield f"{gbase}.next[{oi}].cost", o.cost
                    yield f"{gbase}.failure_cost", g.failure_cost

    def _nearest(self, path: str) -> str:
        """``; did you mean '...'?`` for the closest parameter path (as task files suggest keys)."""
        from vaplan._checks import did_you_mean

        return did_you_mean(str(path), [p for p, _ in self.parameters()])

    def get(self, path: str) -> float:
        """The value of the parameter at ``path`` (see :meth:`parameters`)."""
        node, mode, gi, oi, fld = self._locate(path)
        m = self.nodes[node].modes[mode]
        if gi is None and oi is None and fld == "cost":
            return m.cost
        g = m.groups[gi or 0]
        if oi is None:
            return g.failure_cost
        return getattr(g.outcomes[oi], fld)

    def with_values(self, values: Mapping[str, float] | Iterable[tuple[str, float]]) -> Task:
        """A new task with the parameters at the given key paths replaced.

        Each value is range-checked (:func:`check_parameter`: a ``p`` in ``(0, 1]``, costs ``>= 0``,
        finite); each touched
        group's sum must stay within ``1 + 1e-9`` once the whole batch is applied.
        """
        from vaplan.errors import PlanError

        items = values.items() if isinstance(values, Mapping) else values
        nodes = dict(self.nodes)
        touched: dict[tuple[str, str, int], str] = {}
        for path, value in items:
            node, mode, gi, oi, fld = self._locate(path)
            value = check_parameter(path, fld, value)
            n = nodes[node]
            m = n.modes[mode]
            if gi is None and oi is None and fld == "cost":
                m = replace(m, cost=value)
            else:
                gidx = gi or 0
                g = m.groups[gidx]
                if oi is None:
                    g = replace(g, failure_cost=value)
                else:
                    outs = list(g.outcomes)
                    change: dict[str, Any] = {fld: value}
                    outs[oi] = replace(outs[oi], **change)
                    g = replace(g, outcomes=tuple(outs))
                    if fld == "p":
                        touched[(node, mode, gidx)] = path
                groups = list(m.groups)
                groups[gidx] = g
                m = replace(m, groups=tuple(groups))
            modes = dict(n.modes)
            modes[mode] = m
            nodes[node] = replace(n, modes=MappingProxyType(modes))
        # group sums are checked on the batch's final values, so several p may move together
        for (node, mode, gidx), path in touched.items():
            if sum(o.p for o in nodes[node].modes[mode].groups[gidx].outcomes) > 1 + 1e-9:
                raise PlanError(f"{path}: the group's probabilities would sum to more than 1")
        return replace(self, nodes=MappingProxyType(nodes))

    def _locate(self, path: str) -> tuple[str, str, int | None, int | None, str]:
        from vaplan.errors import PlanError

        m = _PATH_RE.match(path) if isinstance(path, str) else None
        if not m:
            raise PlanError(f"{path}: not a parameter path (e.g. nodes.n1.autonomous.next[0].p){self._nearest(path)}")
        node, mode = m["node"], m["mode"]
        gi = None if m["group"] is None else int(m["group"])
        oi = None if m["outcome"] is None else int(m["outcome"])
        fld = m["field"]
        n = self.nodes.get(node)
        if n is None or mode not in n.modes:
            raise PlanError(f"{path}: no such node or mode{self._nearest(path)}")
        md = n.modes[mode]
        if (gi is not None) != md.grouped and (gi is not None or oi is not None or fld == "failure_cost"):
            raise PlanError(f"{path}: this mode is written with {'groups' if md.grouped else 'next'}")
        if gi is not None and gi >= len(md.groups):
            raise PlanError(f"{path}: no such group")
        g = md.groups[gi or 0] if md.groups else None
        if oi is not None and (g is None or oi >= len(g.outcomes)):
            raise PlanError(f"{path}: no such outcome")
        if oi is None and fld == "p":
            raise PlanError(f"{path}: p belongs to an outcome")
        if oi is None and gi is not None and fld == "cost":
            raise PlanError(f"{path}: a group has no cost; use the mode's cost or an outcome's")
        return node, mode, gi, oi, fld


def _topological_order(nodes: Mapping[str, Node]) -> tuple[list[str], bool]:
    """DFS post-order reversed (a topological order when the graph is acyclic; all targets present),
    and whether the search met a loop (an edge back to a node still on its path)."""
    order: list[str] = []
    state: dict[str, int] = {}
    cyclic = False
    for root in nodes:
        if root in state:
            continue
        stack = [(root, iter(nodes[root].successors()))]
        state[root] = 1
        while stack:
            nid, it = stack[-1]
            for t in it:
                seen = state.get(t)
                if seen is None:
                    state[t] = 1
                    stack.append((t, iter(nodes[t].successors())))
                    break
                if seen == 1:
                    cyclic = True
            else:
                stack.pop()
                state[nid] = 2
                order.append(nid)
    order.reverse()
    return order, cyclic
