"""Drawing the task graph under a plan: DOT (rendered by Graphviz itself) and the built-in SVG layout
colour every node by the plan's mode, label every followed outcome with its p, and draw failures."""

from __future__ import annotations

import pathlib
import shutil
from xml.etree import ElementTree as ET

import pytest

import vaplan
from support import require
from vaplan.cli import main
from vaplan.engine import chosen_groups
from vaplan.errors import PlanError
from vaplan.export.graph import COLORS, to_dot, to_svg
from vaplan.testing import TOY_TASKS

EXAMPLES = pathlib.Path(vaplan.__file__).parent / "examples"
NS = {"s": "http://www.w3.org/2000/svg"}


def expected(task, autonomous):
    """Plainly: node -> kind under the plan, and the (tail, head, label) edges of the followed groups."""
    auto = set(autonomous)
    groups = chosen_groups(task, tuple(s for s in task.switchable if s in auto), every_mode=True)
    kinds, edges = {}, []
    for nid, n in task.nodes.items():
        if n.is_goal:
            kinds[nid] = "goal"
            continue
        mode = "fixed" if n.kind == "fixed" else ("autonomous" if n.subtask in auto else "manual") \
            if n.switchable else next(iter(n.modes))
        kinds[nid] = mode
        g = n.modes[mode].groups[groups.get((nid, mode), 0)]
        edges += [(nid, o.to, f"{o.p:.3g}") for o in g.outcomes]
        if g.failure_probability > 0:
            edges.append((nid, g.failure_to or "abort", f"fail {g.failure_probability:.3g}"))
            if g.failure_to is None:
                kinds["abort"] = "abort"
    return kinds, sorted(edges)


def plans(task):
    return [lv.autonomous for lv in vaplan.levels(task).levels]


@pytest.mark.parametrize("name", ["disinfection", "bin_picking_cluttered", "pick_and_place_vap"])
def test_the_builtin_drawing_shows_the_plan(name):
    task = vaplan.load_task(EXAMPLES / f"{name}.yaml")
    for auto in plans(task):
        root = ET.fromstring(to_svg(task, auto, layout="builtin"))
        kinds, edges = expected(task, auto)
        got = {g.get("data-node"): g.get("class").split()[1] for g in root.iterfind(".//s:g", NS)
               if (g.get("class") or "").startswith("node ")}
        assert got == kinds
        for g in root.iterfind(".//s:g", NS):
            if (g.get("class") or "").startswith("node "):
                shape = g[0]
                assert shape.get("fill") == COLORS[kinds[g.get("data-node")]]
        drawn = sorted((g.get("data-tail"), g.get("data-head"), g.find("s:text", NS).text)
                       for g in root.iterfind(".//s:g", NS) if (g.get("class") or "").startswith("edge"))
        assert drawn == edges


def test_graphviz_renders_the_dot_with_the_same_colours_and_labels():
    require(shutil.which("dot") is not None, "Graphviz dot (apt-get install graphviz)")
    task = vaplan.load_task(EXAMPLES / "disinfection.yaml")
    for auto in plans(task)[::3]:
        svg = to_svg(task, auto, layout="dot")
        root = ET.fromstring(svg)
        kinds, edges = expected(task, auto)
        fills = {}
        labels = []
        for g in root.iterfind(".//s:g", NS):
            title = g.find("s:title", NS)
            if g.get("class") == "node":
                fills[title.text] = next(el.get("fill") for el in g if el.get("fill") not in (None, "none"))
            elif g.get("class") == "edge":
                tail, head = title.text.split("->")
                labels.append((tail, head, " ".join(t.text for t in g.iterfind("s:text", NS))))
        assert fills == {nid: COLORS[k] for nid, k in kinds.items()}
        assert sorted(labels) == edges
    assert 'style=dashed' in to_dot(task, plans(task)[0])


def test_layouts_and_their_errors(monkeypatch):
    task = vaplan.loads_task(TOY_TASKS["pick"])
    monkeypatch.setenv("PATH", "/nonexistent")
    assert "data-node" in to_svg(task, ["locate"])  # auto without dot: the built-in layout
    with pytest.raises(PlanError, match="needs Graphviz's dot"):
        to_svg(task, ["locate"], layout="dot")
    with pytest.raises(PlanError, match="layout must be one of 'auto', 'dot', 'builtin', got"):
        to_svg(task, [], layout="neato")
    with pytest.raises(PlanError, match="unknown subtask"):
        to_dot(task, ["fly"])


def test_an_abort_is_drawn_as_its_own_node():
    task = vaplan.loads_task(TOY_TASKS["chain"])
    kinds, edges = expected(task, [])
    assert "abort" in kinds and any(h == "abort" for _, h, _ in edges)
    assert '"abort" [label="abort", fillcolor="#fc9272", shape=octagon]' in to_dot(task, [])


def test_vaplan_draw_and_export_to_dot(tmp_path, capsys):
    f = tmp_path / "pick.yaml"
    f.write_text(TOY_TASKS["pick"])
    out = tmp_path / "task.svg"
    assert main(["draw", str(f), "--level", "1", "-o", str(out), "--layout", "builtin"]) == 0
    assert f"written to {out}" in capsys.readouterr().err
    kinds, _ = expected(vaplan.load_task(f), ["locate"])
    root = ET.fromstring(out.read_text())
    assert {g.get("data-node"): g.get("class").split()[1] for g in root.iterfind(".//s:g", NS)
            if (g.get("class") or "").startswith("node ")} == kinds
    assert main(["draw", str(f), "--autonomous", "grasp", "-o", str(tmp_path / "t.dot")]) == 0
    capsys.readouterr()
    assert (tmp_path / "t.dot").read_text() == to_dot(vaplan.load_task(f), ["grasp"])
    assert main(["export", str(f), "--to", "dot", "--autonomous", "grasp"]) == 0
    assert capsys.readouterr().out == to_dot(vaplan.load_task(f), ["grasp"])
    assert main(["draw", str(f), "-o", str(tmp_path / "t.png")]) == 2
    assert "unsupported extension (use .svg, .dot, .gv)" in capsys.readouterr().err
    assert main(["draw", str(f), "--layout", "builtin"]) == 0
    assert capsys.readouterr().out.startswith("<svg")
