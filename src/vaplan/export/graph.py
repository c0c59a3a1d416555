"""A picture of the task graph under a plan: Graphviz DOT, and SVG (by Graphviz ``dot`` when it is
installed, else a built-in layered layout).

Every node is drawn with its id and what the plan runs there: an assignable node's subtask and mode
(``autonomous`` blue, ``manual`` orange), a fixed step grey, a goal green. Edges are the outcomes of
the group the plan follows at each node (:func:`vaplan.engine.chosen_groups`, as the executive and
the exports do), labelled with ``p``; a failure that goes somewhere (``failure_to``) is a dashed red
edge labelled ``fail`` and its probability, a failure that ends the task an edge to an ``abort``
node. The built-in layout puts each node in the column of its distance from the start along the
drawn edges (nodes no edge reaches come last) and draws edges back or within a column as arcs.

A task with modes of its own is drawn under a *modes plan* (subtask -> mode): an assignable node
shows the mode it runs (:func:`vaplan.model.resolve`, the nearest degree), coloured by that mode
(``autonomous`` and ``manual`` as above, the other modes from :data:`EXTRA_COLORS` in declaration
order), and, when it offers several, every mode it offers; the legend lists the task's modes.
"""

from __future__ import annotations

import html
import shutil
import subprocess
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from vaplan._checks import check_choice
from vaplan.engine import chosen_groups, plan_vector
from vaplan.errors import PlanError
from vaplan.model import (
    AUTONOMOUS,
    MANUAL,
    Task,
    check_modes_plan,
    fixed_view,
    modes_for_plan,
    modes_of_autonomous,
)

__all__ = ["to_dot", "to_svg", "graph_of", "mode_colors", "plan_runs", "COLORS", "EXTRA_COLORS", "LAYOUTS"]

#: Fill colours by what a node is under the plan.
COLORS = {AUTONOMOUS: "#9ecae1", MANUAL: "#fdae6b", "fixed": "#d9d9d9", "goal": "#a1d99b", "abort": "#fc9272"}
#: Fill colours of the modes other than ``autonomous`` and ``manual``, in declaration order (cycled).
EXTRA_COLORS = ("#bcbddc", "#fdd0a2", "#c6dbef", "#fa9fb5", "#ffffb3", "#d4b9da")
LAYOUTS = ("auto", "dot", "builtin")
ABORT = "abort"  # the drawn node a failure without failure_to goes to


@dataclass(frozen=True)
class _Node:
    id: str
    kind: str  # autonomous | manual | fixed | goal | abort, or the mode it runs
    label: str
    fill: str = ""


@dataclass(frozen=True)
class _Edge:
    tail: str
    head: str
    label: str
    failure: bool


def mode_colors(task: Task) -> dict[str, str]:
    """Fill colour per kind of drawn node: :data:`COLORS` on a two-mode task; on a task with modes
    of its own each declared mode (``autonomous`` and ``manual`` as :data:`COLORS`, the others from
    :data:`EXTRA_COLORS`), then ``fixed``, ``goal``, ``abort``.

    Parameters
    ----------
    task : Task
        The task.

    Returns
    -------
    dict of str to str
        Kind -> colour, in legend order.
    """
    if not task.multimode:
        return dict(COLORS)
    out: dict[str, str] = {}
    extra = 0
    for m in task.modes:
        if m in (AUTONOMOUS, MANUAL):
            out[m] = COLORS[m]
        else:
            out[m] = EXTRA_COLORS[extra % len(EXTRA_COLORS)]
            extra += 1
    out.update({k: COLORS[k] for k in ("fixed", "goal", "abort")})
    return out


def plan_runs(task: Task, autonomous: Iterable[str] = (), modes: Mapping[str, str] | None = None):
    """``(node -> mode, (node, mode) -> group, modes plan)`` of a plan on a task with modes of its
    own: ``modes`` (completed by :func:`vaplan.model.check_modes_plan`), else the plan ``autonomous``
    means (:func:`vaplan.model.modes_of_autonomous`); the groups those the plan follows."""
    plan = check_modes_plan(task, modes) if modes is not None else modes_of_autonomous(task, list(autonomous))
    runs = modes_for_plan(task, plan)
    view = chosen_groups(fixed_view(task, plan), (), every_mode=True)
    return runs, {(nid, runs[nid]): gi for (nid, _), gi in view.items()}, plan


def _title(task: Task, autonomous: Iterable[str], modes: Mapping[str, str] | None) -> str:
    if task.multimode:
        plan = plan_runs(task, autonomous, modes)[2]
        return f"{task.name} (modes: {', '.join(f'{s}={m}' for s, m in plan.items()) or 'none'})"
    if modes is not None:
        autonomous = [s for s, m in check_modes_plan(task, modes).items() if m == AUTONOMOUS]
    plan = ", ".join(s for s in task.switchable if s in set(autonomous)) or "none"
    return f"{task.name} (autonomous: {plan})"


def graph_of(task: Task, autonomous: Iterable[str] = (), *,
             modes: Mapping[str, str] | None = None) -> tuple[list[_Node], list[_Edge]]:
    """The nodes and edges drawn for ``task`` under the plan ``autonomous`` (module docstring), or
    the modes plan ``modes``."""
    if task.multimode:
        return _graph_of_modes(task, autonomous, modes)
    if modes is not None:
        autonomous = [s for s, m in check_modes_plan(task, modes).items() if m == AUTONOMOUS]
    plan = list(autonomous)
    plan_vector(task, plan)  # unknown subtasks -> PlanError
    auto = {s for s in plan if s in task.switchable}
    groups = chosen_groups(task, tuple(s for s in task.switchable if s in auto), every_mode=True)
    nodes: list[_Node] = []
    edges: list[_Edge] = []
    aborts = False
    for nid, n in task.nodes.items():
        if n.is_goal:
            nodes.append(_Node(nid, "goal", f"{nid}\ngoal", COLORS["goal"]))
            continue
        if n.kind == "fixed":
            mname, kind, label = "fixed", "fixed", f"{nid}\nfixed"
        else:
            mname = (AUTONOMOUS if n.subtask in auto else MANUAL) if n.switchable else next(iter(n.modes))
            kind, label = mname, f"{nid}\n{n.subtask}: {mname}"
        mode = n.modes[mname]
        g = mode.groups[groups.get((nid, mname), 0)]
        nodes.append(_Node(nid, kind, label, COLORS[kind]))
        aborts |= _edges(edges, nid, g)
    if aborts:
        nodes.append(_Node(ABORT, "abort", "abort", COLORS["abort"]))
    return nodes, edges


def _edges(edges: list[_Edge], nid: str, g) -> bool:
    """Append the followed group's edges; whether a failure there ends the task."""
    for o in g.outcomes:
        edges.append(_Edge(nid, o.to, f"{o.p:.3g}", False))
    if g.failure_probability > 0:
        edges.append(_Edge(nid, g.failure_to or ABORT, f"fail {g.failure_probability:.3g}", True))
        return g.failure_to is None
    return False


def _graph_of_modes(task: Task, autonomous: Iterable[str], modes: Mapping[str, str] | None):
    runs, groups, _ = plan_runs(task, autonomous, modes)
    colors = mode_colors(task)
    nodes: list[_Node] = []
    edges: list[_Edge] = []
    aborts = False
    for nid, n in task.nodes.items():
        if n.is_goal:
            nodes.append(_Node(nid, "goal", f"{nid}\ngoal", colors["goal"]))
            continue
        mname = runs[nid]
        if n.kind == "fixed":
            nodes.append(_Node(nid, "fixed", f"{nid}\nfixed", colors["fixed"]))
        else:
            label = f"{nid}\n{n.subtask}: {mname}"
            if len(n.modes) > 1:
                label += f"\noffers {', '.join(m for m in task.modes if m in n.modes)}"
            nodes.append(_Node(nid, mname, label, colors[mname]))
        aborts |= _edges(edges, nid, n.modes[mname].groups[groups.get((nid, mname), 0)])
    if aborts:
        nodes.append(_Node(ABORT, "abort", "abort", colors["abort"]))
    return nodes, edges


def _q(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'


def to_dot(task: Task, autonomous: Iterable[str] = (), *, modes: Mapping[str, str] | None = None) -> str:
    """Graphviz DOT of ``task`` under the plan ``autonomous`` (module docstring).

    Parameters
    ----------
    task : Task
    autonomous : iterable of str
        The plan's autonomous subtasks.
    modes : mapping of str to str, optional
        A modes plan (subtask -> mode) instead of ``autonomous``.

    Returns
    -------
    str
        The DOT text (``dot -Tsvg`` renders it).

    Examples
    --------
    >>> from vaplan.testing import toy_task
    >>> dot = to_dot(toy_task("pick"), ["locate"])
    >>> '"find" -> "take" [label="0.9"' in dot and 'locate: autonomous' in dot
    True
    """
    autonomous = list(autonomous)
    nodes, edges = graph_of(task, autonomous, modes=modes)
    out = [f"digraph {_q(task.name)} {{",
           f"  label={_q(_title(task, autonomous, modes))}; labelloc=t; rankdir=LR;",
           '  node [shape=box, style="rounded,filled", fontname="Helvetica", fontsize=11];',
           '  edge [fontname="Helvetica", fontsize=10];']
    for nd in nodes:
        shape = {"goal": ", shape=doublecircle", "abort": ", shape=octagon"}.get(nd.kind, "")
        out.append(f'  {_q(nd.id)} [label={_q(nd.label)}, fillcolor="{nd.fill}"{shape}];')
    for e in edges:
        style = ', style=dashed, color="#d62728", fontcolor="#d62728"' if e.failure else ""
        out.append(f"  {_q(e.tail)} -> {_q(e.head)} [label={_q(e.label)}{style}];")
    out.append("}")
    return "\n".join(out) + "\n"


def to_svg(task: Task, autonomous: Iterable[str] = (), *, layout: str = "auto",
           modes: Mapping[str, str] | None = None) -> str:
    """An SVG drawing of ``task`` under the plan ``autonomous``.

    Parameters
    ----------
    task : Task
    autonomous : iterable of str
        The plan's autonomous subtasks.
    modes : mapping of str to str, optional
        A modes plan (subtask -> mode) instead of ``autonomous``.
    layout : {"auto", "dot", "builtin"}
        ``dot``: Graphviz (a :class:`~vaplan.errors.PlanError` when it is not installed);
        ``builtin``: the layered layout of this module; ``auto``: Graphviz when ``dot`` is on the
        PATH, else the built-in one.

    Returns
    -------
    str
        The SVG document.
    """
    if layout not in LAYOUTS:
        check_choice(layout, "layout", LAYOUTS, error=PlanError)
    autonomous = list(autonomous)
    dot = shutil.which("dot") if layout != "builtin" else None
    if layout == "dot" and dot is None:
        raise PlanError("layout 'dot' needs Graphviz's dot on the PATH (apt-get install graphviz); "
                        "the built-in layout needs nothing")
    if dot is not None:
        proc = subprocess.run([dot, "-Tsvg"], input=to_dot(task, autonomous, modes=modes), capture_output=True,
                              text=True, timeout=120)
        if proc.returncode != 0:
            raise PlanError(f"dot failed: {(proc.stderr.strip().splitlines() or ['?'])[0]}")
        return proc.stdout
    return _builtin_svg(task, autonomous, modes)


# -- the built-in layout ---------------------------------------------------------------------------
_W, _H, _DX, _DY, _M = 150, 44, 210, 80, 30  # node box, column and row pitch, margin


def _columns(task: Task, nodes: list[_Node], edges: list[_Edge]) -> dict[str, tuple[int, int]]:
    """Node -> (column, row): columns by breadth-first distance from the start along the edges."""
    succ: dict[str, list[str]] = {nd.id: [] for nd in nodes}
    for e in edges:
        succ[e.tail].append(e.head)
    depth = {task.start: 0}
    queue = [task.start]
    for nid in queue:
        for t in succ[nid]:
            if t not in depth:
                depth[t] = depth[nid] + 1
                queue.append(t)
    last = max(depth.values(), default=0) + 1
    for nd in nodes:  # unreachable nodes (and the abort node if nothing reached it) after the rest
        depth.setdefault(nd.id, last)
    rows: dict[int, int] = {}
    place = {}
    for nd in sorted(nodes, key=lambda n: (depth[n.id], queue.index(n.id) if n.id in queue else len(queue))):
        d = depth[nd.id]
        place[nd.id] = (d, rows.get(d, 0))
        rows[d] = rows.get(d, 0) + 1
    return place


def _box(task: Task, nodes: list[_Node]) -> tuple[int, int, int, int]:
    """Box width and height, column and row pitch: the module's on a two-mode task; on a task with
    modes of its own wide and tall enough for the longest label line and three lines."""
    if not task.multimode:
        return _W, _H, _DX, _DY
    longest = max((len(line) for nd in nodes for line in nd.label.split("\n")), default=0)
    w = max(_W, 7 * longest + 16)
    h = _H + 12
    return w, h, _DX + (w - _W), _DY + (h - _H)


def _builtin_svg(task: Task, autonomous: list[str], modes: Mapping[str, str] | None) -> str:
    nodes, edges = graph_of(task, autonomous, modes=modes)
    bw, bh, dx, dy = _box(task, nodes)
    place = _columns(task, nodes, edges)
    n_cols = max(c for c, _ in place.values()) + 1
    n_rows = max(r for _, r in place.values()) + 1
    seen: dict[tuple[str, str], int] = {}
    arcs = []  # per edge: its arc's height (0: a straight line); parallel edges get higher arcs
    for e in edges:
        k = seen[(e.tail, e.head)] = seen.get((e.tail, e.head), -1) + 1
        straight = place[e.head][0] > place[e.tail][0] and k == 0
        arcs.append(0.0 if straight else 40 + 18 * k + 12 * abs(place[e.head][0] - place[e.tail][0]))
    top0 = _M + 30 + max(arcs, default=0.0)  # room above the boxes for the arcs
    width, height = 2 * _M + (n_cols - 1) * dx + bw, top0 + (n_rows - 1) * dy + bh + _M + 40

    def centre(nid):
        c, r = place[nid]
        return _M + c * dx + bw / 2, top0 + r * dy + bh / 2

    esc = html.escape
    title = esc(_title(task, autonomous, modes))
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" height="{height:.0f}" '
           f'viewBox="0 0 {width:.0f} {height:.0f}" font-family="Helvetica, Arial, sans-serif">',
           f"<title>{title}</title>",
           '<defs><marker id="arrow" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="7" markerHeight="7" '
           'orient="auto-start-reverse"><path d="M0,0 L10,5 L0,10 z" fill="context-stroke"/></marker></defs>',
           f'<text x="{width / 2:.0f}" y="{_M - 8}" text-anchor="middle" font-size="14">'
           f"{title}</text>"]
    goals = {nd.id for nd in nodes if nd.kind == "goal"}
    for e, lift in zip(edges, arcs, strict=True):
        (x1, y1), (x2, y2) = centre(e.tail), centre(e.head)
        colour = "#d62728" if e.failure else "#444"
        dash = ' stroke-dasharray="6 4"' if e.failure else ""
        if not lift:  # forward: a straight line, box edge to box edge (a goal's ellipse is narrower)
            sx, ex = x1 + bw / 2, x2 - bw / 2 + (20 if e.head in goals else 0)
            d = f"M{sx:.1f},{y1:.1f} L{ex:.1f},{y2:.1f}"
            lx, ly = (sx + ex) / 2, (y1 + y2) / 2 - 5
        else:  # back, within a column, a self-loop or a second edge: an arc above the boxes
            if e.tail == e.head:
                sx, ex = x1 - bw / 4, x1 + bw / 4
            else:
                sx, ex = x1, x2
            top = min(y1, y2) - bh / 2
            d = f"M{sx:.1f},{top:.1f} C{sx:.1f},{top - 4 / 3 * lift:.1f} {ex:.1f},{top - 4 / 3 * lift:.1f} {ex:.1f},{top:.1f}"
            lx, ly = (sx + ex) / 2, top - lift - 4  # the curve's apex is ``lift`` above its ends
        out.append(f'<g class="edge{" failure" if e.failure else ""}" data-tail="{esc(e.tail)}" '
                   f'data-head="{esc(e.head)}"><path d="{d}" fill="none" stroke="{colour}" '
                   f'stroke-width="1.4"{dash} marker-end="url(#arrow)"/>'
                   f'<text x="{lx:.1f}" y="{ly:.1f}" text-anchor="middle" font-size="11" fill="{colour}">'
                   f"{esc(e.label)}</text></g>")
    for nd in nodes:
        x, y = centre(nd.id)
        lines = nd.label.split("\n")
        shape = (f'<ellipse cx="{x:.1f}" cy="{y:.1f}" rx="{bw / 2 - 20}" ry="{bh / 2}"' if nd.kind == "goal" else
                 f'<rect x="{x - bw / 2:.1f}" y="{y - bh / 2:.1f}" width="{bw}" height="{bh}" '
                 f'rx="{4 if nd.kind == "abort" else 10}"')
        text = "".join(f'<tspan x="{x:.1f}" dy="{0 if i == 0 else 14}">{esc(t)}</tspan>' for i, t in enumerate(lines))
        out.append(f'<g class="node {nd.kind}" data-node="{esc(nd.id)}">{shape} fill="{nd.fill}" '
                   f'stroke="#333"/><text x="{x:.1f}" y="{y - 7 * (len(lines) - 1) + 4:.1f}" text-anchor="middle" '
                   f'font-size="12">{text}</text></g>')
    legend_y = height - 18
    for i, (kind, colour) in enumerate(mode_colors(task).items()):
        lx = _M + i * 110
        out.append(f'<rect x="{lx}" y="{legend_y - 10}" width="12" height="12" fill="{colour}" stroke="#333"/>'
                   f'<text x="{lx + 17}" y="{legend_y}" font-size="11">{kind}</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"
