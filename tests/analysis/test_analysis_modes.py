"""The analyses that plan over two modes (the handover threshold) refuse a task with modes of its
own, by name (not a silent answer for its two-mode view); uncertainty and the online planner plan
over every mode."""

from __future__ import annotations

import pytest

import vaplan
from vaplan.analysis import OnlinePlanner, handover_threshold, sensitivity, uncertainty


@pytest.fixture
def scenes(examples_dir):
    return vaplan.load_task(examples_dir / "disinfection_scenes.yaml")


@pytest.mark.parametrize("call, what", [
    (lambda t: handover_threshold(t, "nodes.track.autonomous.cost"), "handover_threshold"),
], ids=["handover"])
def test_two_mode_analyses_refuse_several_modes(scenes, call, what):
    with pytest.raises(vaplan.PlanError, match=f"^{what} handles tasks with the modes autonomous and manual only"):
        call(scenes)


def test_they_still_take_the_same_cell_in_one_context_of_two_modes(examples_dir):
    task = vaplan.load_task(examples_dir / "disinfection.yaml")
    assert sensitivity(task).plan == tuple(vaplan.optimum(task).autonomous)


def test_uncertainty_and_the_online_planner_plan_over_every_mode(scenes):
    ladder = vaplan.levels(scenes)
    res = uncertainty(scenes, samples=10)
    assert [row["modes"] for row in res.to_dict()["levels"]] == [lv.modes for lv in ladder.levels]
    assert OnlinePlanner(scenes).levels() == ladder
