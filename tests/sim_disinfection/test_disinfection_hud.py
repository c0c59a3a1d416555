"""The operator's HUD in the disinfection cell: readout windows, depth by ray casts, the glance
cache, the public hooks the experiment uses, the low performer."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support import require_module
from vaplan.sim.disinfection.door_modules import DoorModules
from vaplan.sim.disinfection.door_operators import glance, make_disinfection_operators
from vaplan.sim.disinfection.door_state import TrialState

pytestmark = [pytest.mark.timeout(300)]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), holes=st.floats(0.0, 0.9))
def test_readout_windows_are_the_hud_distances_windows(seed, holes):
    """Every pixel of hud_window_pixels' windows, medianed, is hud_distances (plain reference)."""
    from vaplan.sim.disinfection import door_perception as vis

    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.3, 3.0, (240, 320)).astype(np.float32)
    depth[rng.random(depth.shape) < holes] = 0.0
    want = vis.hud_distances(depth)
    for (cols, rows), w in zip(vis.hud_window_pixels(240, 320), want, strict=True):
        z = depth[rows, cols]
        got = float(np.median(z[z > 0.05])) if (z > 0.05).any() else math.nan
        assert (math.isnan(got) and math.isnan(w)) or got == w


@pytest.fixture(scope="module")
def mujoco():
    return require_module("mujoco")


def _cell(kind="knob", seed=0, yaw=0.0):
    from vaplan.sim.disinfection.door_world import DOOR_X, DoorCell, generate_door_scene

    sc = replace(generate_door_scene(kind, seed=seed).clean(), start=(DOOR_X - 1.2, 0.1, yaw))
    return DoorCell(sc, seed=seed)


@pytest.mark.parametrize("kind,yaw", [("knob", 0.0), ("lever", 0.2), ("bar", -0.15)])
def test_depth_by_ray_casts_matches_the_rendered_depth(mujoco, kind, yaw):
    cell = _cell(kind, seed=3, yaw=yaw)
    f = cell.frame()
    rng = np.random.default_rng(0)
    cols, rows = rng.integers(0, cell.width, 400), rng.integers(0, cell.height, 400)
    z = cell.depth_at(cols, rows)
    ref = f.depth[rows, cols]
    both = (z > 0) & (ref > 0)
    assert both.mean() > 0.8  # the rendered frame drops 2 % in clusters and some edges
    err = np.abs(z[both] - ref[both])
    assert np.median(err) < 0.01 and np.quantile(err, 0.9) < 0.03  # noise 2 mm/m^2, edges
    cell.close()


def test_a_still_robot_shows_the_same_picture_a_moving_one_a_new_one(mujoco):

    cell = _cell()
    st_ = TrialState("t", cell)
    f1 = glance(st_, depth=False)
    assert f1.depth is None and f1.rgb is not None
    cell.hold()
    assert glance(st_, depth=False) is f1 and cell.frames_rendered == 1
    f2 = glance(st_)  # needs depth: the cached picture has none
    assert f2.depth is not None and cell.frames_rendered == 2
    cell.drive(0.2, 0.0, 0.0)
    cell.advance(2)
    f3 = glance(st_, depth=False)
    assert f3 is not f2 and cell.frames_rendered == 3
    cell.close()


def test_experiment_scenes_are_the_providers_own(mujoco):
    """layout_seed is the seed DoorModules builds a trial's layout from; cell() is that layout."""
    from types import SimpleNamespace

    from vaplan.sim.disinfection.door_world import generate_door_scene

    mods = DoorModules(seed=11)
    ctx = SimpleNamespace(trial_id="dataauto-op1-001")
    cell = mods.cell(ctx)
    assert cell.scene == generate_door_scene(seed=mods.layout_seed("dataauto-op1-001"))
    assert mods.cell(ctx) is cell  # the same trial keeps its cell
    assert mods.layout_seed("a") != mods.layout_seed("b") and DoorModules(seed=12).layout_seed("a") != mods.layout_seed("a")
    mods.close()


def test_low_performer_is_worse_at_every_skill():

    avg = make_disinfection_operators(3, seed=2)
    low = make_disinfection_operators(3, seed=2, operator_set="low")
    worse_if_larger = {"px_noise", "angle_noise", "height_noise", "latency", "hand_noise", "tolerance_px",
                       "tolerance_angle", "tolerance_height", "recheck", "think"}
    for a, b in zip(avg, low, strict=True):
        for fl in fields(a):
            if fl.name in worse_if_larger:
                assert getattr(b, fl.name) > getattr(a, fl.name), fl.name
        assert b.novice >= a.novice and b.aggressiveness < a.aggressiveness
