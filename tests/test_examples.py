"""The bundled examples: one source (examples/), the packaged copy agrees, every file states its
sources and assumptions, and the thesis' failure models are written as transitions."""

from __future__ import annotations

import pathlib

import pytest

import vaplan

ROOT = pathlib.Path(__file__).resolve().parent.parent / "examples"
PACKAGED = pathlib.Path(vaplan.__file__).parent / "examples"
NAMES = sorted(p.name for p in ROOT.glob("*.yaml"))


def test_packaged_examples_agree_with_the_source():
    assert NAMES, "no examples found"
    assert sorted(p.name for p in PACKAGED.glob("*.yaml")) == NAMES
    for name in NAMES:
        assert (PACKAGED / name).read_bytes() == (ROOT / name).read_bytes(), name


@pytest.mark.parametrize("name", NAMES)
def test_every_example_states_its_sources_and_assumptions(name):
    text = (ROOT / name).read_text()
    header = text[: text.index("format: vaplan/1")]
    assert header.startswith("#")
    assert "Sources" in header and "Assumptions" in header, name
    vaplan.load_task(ROOT / name)  # and it loads


@pytest.mark.parametrize("name", NAMES)
def test_failures_go_somewhere(name):
    """Model I resets, Model II resets or falls back, Model III goes back, Ch. 6 restarts: every
    failure mass of the bundled examples continues at a node (none is a flat terminal cost)."""
    task = vaplan.load_task(ROOT / name)
    for nid, node in task.nodes.items():
        for mode in node.modes.values():
            for g in mode.groups:
                if g.failure_probability > 0:
                    assert g.failure_to is not None, (name, nid)


@pytest.mark.parametrize("name", ["disinfection.yaml", "disinfection_low_performer.yaml"])
def test_disinfection_failure_models(name):
    """Section 5.2's list: Model III forward (P1, P2 to object tracking), Model III back (P7 to
    placement), Model I (reset), Model II (P4: reset or back to alignment; P6: reset or, our choice,
    back to kinematic bounding, which the file states)."""
    task = vaplan.load_task(ROOT / name)

    def dest(node, mode, group=0):
        return task.nodes[node].modes[mode].groups[group].failure_to

    assert dest("track", "autonomous") == "S" and dest("tracking_mode", "manual") == "S"  # Model I
    assert dest("kinematics", "autonomous") == "S" and dest("kinematics", "manual", 1) == "align"  # II
    assert dest("placement", "autonomous") == "S" and dest("placement", "manual") == "kinematics"  # II
    for node, mode in (("target_id", "autonomous"), ("target_id", "manual"), ("align", "manual"),
                       ("align_auto", "autonomous")):  # Model III forward, at the feedforward cost
        assert dest(node, mode) == "track" and task.nodes[node].modes[mode].groups[0].failure_cost == 0
    assert dest("coverage", "manual") == dest("coverage", "autonomous") == "placement"  # Model III back
    header = (ROOT / name).read_text().split("format: vaplan/1")[0]
    assert "P6" in header and "Our choice" in header and "`kinematics`" in header
