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


def test_disinfection_failure_models():
    task = vaplan.load_task(ROOT / "disinfection.yaml")

    def dest(node, mode, group=0):
        return task.nodes[node].modes[mode].groups[group].failure_to

    assert dest("track", "autonomous") == "S" and dest("tracking_mode", "manual") == "S"  # Model I
    assert dest("kinematics", "autonomous") == "S" and dest("kinematics", "manual", 1) == "align"  # II
    assert dest("target_id", "autonomous") == "target_id" and dest("coverage", "manual") == "placement"  # III
