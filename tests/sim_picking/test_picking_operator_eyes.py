"""The simulated operator's perception: it sees only the HUD frame (fingers in view, artefacts)."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from support import require as require_service
from vaplan.sim import OperatorModel  # noqa: E402
from vaplan.sim.picking import pick_judge as judge  # noqa: E402
from vaplan.sim.picking.pick_operators import HumanEyes, Sight, colour_blobs  # noqa: E402
from vaplan.sim.picking.pick_perception import hud_frame, item_colours  # noqa: E402
from vaplan.sim.picking.pick_world import CLEAN, FINGER_LENGTH, Cell, generate_cell_scene  # noqa: E402


@pytest.fixture(scope="module")
def cell():
    require_service(importlib.util.find_spec("mujoco") is not None, "mujoco (the sim extra)")
    c = Cell(generate_cell_scene("uncluttered", seed=1000, n_clutter=0))
    yield c
    c.close()


def _eyes(cell, **kw):
    op = OperatorModel("t", px_noise=0.0, angle_noise=0.0, height_noise=0.0, **kw)
    return HumanEyes(op, np.random.default_rng(0), item_colours(cell.width, cell.height), finger_length=FINGER_LENGTH)


def test_hud_frame_shows_the_fingers_the_robot_does_not_see():
    # the clean world: with the ring light the bin's highlight takes the centre readout away
    cell = Cell(generate_cell_scene("uncluttered", seed=1000, n_clutter=0, realism=CLEAN))
    hud = hud_frame(cell, np.random.default_rng(0))
    robot = cell.frame(segmentation=False)
    h, w = robot.depth.shape
    band = (slice(h // 2 - 3, h // 2 + 3), slice(0, 20))  # the left finger near the image edge
    assert np.nanmedian(hud.depth[band]) < 0.3 < np.median(robot.depth[band])
    r = hud.readouts()
    assert r["left"] == pytest.approx(cell.pose[2], abs=0.02)  # the table, clear of the fingers
    assert r["center"] is not None and r["center"] <= r["left"] + 0.01


def test_operator_finds_the_item_nearest_the_centre_from_the_image_alone(cell):
    eyes = _eyes(cell)
    sight, mask = eyes.choose(hud_frame(cell, np.random.default_rng(1), depth=False))
    f = cell.frame(segmentation=True, gripper=True, depth=False)
    obj = judge.object_of_region(f, mask, purity=0.5, coverage=0.2)  # the judge's eye only
    assert obj is not None and obj < cell.scene.n_targets
    # the item they chose is the visible target nearest the centre (ground truth, for the test)
    proj = [cell.project(cell.object_position(i)) for i in range(cell.scene.n_targets)]
    d = [math.hypot(p[0] - (cell.width - 1) / 2, p[1] - (cell.height - 1) / 2)
         if 0 <= p[0] < cell.width and 0 <= p[1] < cell.height else math.inf for p in proj]
    assert obj == int(np.argmin(d))
    seen = eyes.look(hud_frame(cell, np.random.default_rng(2)), sight)
    assert math.hypot(seen.col - proj[obj][0], seen.row - proj[obj][1]) < 6
    # height to go from the readouts: (table - finger) - max(quarter of the object, clearance)
    assert cell.pose[2] - FINGER_LENGTH - 0.03 < seen.togo < cell.pose[2] - FINGER_LENGTH - 0.01


def test_a_colour_nobody_shows_is_not_seen(cell):
    hud = hud_frame(cell, np.random.default_rng(3), depth=False)
    assert colour_blobs(hud.rgb, (0.9, 0.05)) == []
    eyes = _eyes(cell)
    assert eyes.look(hud, Sight((0.02, 0.02), 10.0, 10.0)) is None  # out of view: no estimate
