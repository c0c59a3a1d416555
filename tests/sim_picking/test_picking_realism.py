"""The cell's sources of failure (world and sensors) and the specified item (real MuJoCo, no mocks)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from support import require_module

require_module("mujoco")
require_module("cv2")

from vaplan.sim.picking import pick_judge as judge  # noqa: E402
from vaplan.sim.picking.pick_modules import CellModules  # noqa: E402
from vaplan.sim.picking.pick_operators import HumanEyes, make_cell_operators  # noqa: E402
from vaplan.sim.picking.pick_perception import (  # noqa: E402
    DARK_LEVEL,
    SATURATED,
    RobotPerception,
    camera_artefacts,
    hud_frame,
    item_colours,
)
from vaplan.sim.picking.pick_state import Estimate, TrialState  # noqa: E402
from vaplan.sim.picking.pick_world import (  # noqa: E402
    CLEAN,
    FINGER_LENGTH,
    N_TARGETS,
    REALISM,
    Cell,
    extrinsic_error,
    generate_cell_scene,
)


def test_realism_draws_materials_reproducibly_and_clean_has_none():
    a = generate_cell_scene("cluttered", seed=11)
    assert a == generate_cell_scene("cluttered", seed=11)
    clean = generate_cell_scene("cluttered", seed=11, realism=CLEAN)
    assert set(clean.alpha) == {1.0} and set(clean.friction) == {1.2} and set(clean.mass) == {0.08}
    assert clean.ring_light == clean.bin_specular == 0.0
    clear = dark = 0
    for seed in range(30):
        sc = generate_cell_scene("cluttered", seed=seed)
        assert all(x == 1.0 for x in sc.alpha[:N_TARGETS])  # the items are never clear
        assert all(REALISM.friction[0] <= f <= REALISM.friction[1] for f in sc.friction)
        assert all(REALISM.mass[0] <= m <= REALISM.mass[1] for m in sc.mass)
        clear += sum(x < 1.0 for x in sc.alpha)
        dark += sum(max(o.rgb) < 0.2 for o in sc.clutter)
    # 30 layouts x 4 clutter objects: the shares are REALISM's, within sampling error
    assert abs(clear / 120 - REALISM.transparent_share) < 0.15
    assert abs(dark / 120 - REALISM.dark_share) < 0.15


def test_stacked_objects_lie_on_another_never_in_a_tower():
    on_top = 0
    for seed in range(20):
        c = Cell(generate_cell_scene("cluttered", seed=seed, realism=replace(CLEAN, stack_share=1.0)))
        z = [c.object_position(i)[2] for i in range(len(c.scene.objects))]
        on_top += sum(h > 0.045 for h in z)
        assert max(z) < 0.12  # at most two deep
    assert on_top >= 20  # with stack_share 1 objects do come to rest on others


def test_clear_objects_are_in_the_colour_image_not_in_depth():
    sc = generate_cell_scene("uncluttered", seed=3, realism=CLEAN)
    sc = replace(sc, alpha=tuple(0.3 if i == N_TARGETS else 1.0 for i in range(len(sc.objects))))
    c = Cell(sc)
    f = c.frame()
    m = f.segmentation == N_TARGETS
    assert m.sum() > 50
    # the depth camera reads the table behind the clear object
    assert np.median(f.depth[m]) == pytest.approx(c.pose[2], abs=0.003)
    opaque = f.segmentation == 0
    assert np.median(f.depth[opaque]) < c.pose[2] - 0.01


def test_saturated_and_dark_pixels_lose_their_depth():
    rng = np.random.default_rng(0)
    rgb = np.full((40, 40, 3), 128, np.uint8)
    rgb[:10] = SATURATED + 5
    rgb[10:20] = DARK_LEVEL // 2
    depth = np.full((40, 40), 0.5, np.float32)
    _, d = camera_artefacts(rgb, depth, rng)
    assert (d[:10] == 0).all()
    dark_holes = (d[10:20] == 0).mean()
    grey_holes = (d[20:] == 0).mean()
    assert dark_holes > 0.3 and grey_holes < 0.02


def test_extrinsic_error_moves_the_image_and_only_the_judge_knows():
    ext = (0.02, -0.01, math.radians(2.0))
    sc = generate_cell_scene("uncluttered", seed=5, realism=CLEAN)
    c = Cell(sc, extrinsic=ext)
    f = c.frame()
    for i in range(N_TARGETS):
        ys, xs = np.nonzero(f.segmentation == i)
        if xs.size < 50:
            continue
        top = c.object_position(i)
        seen = np.array([xs.mean(), ys.mean()])
        true = np.array(c.project(top, true_camera=True)[:2])
        believed = np.array(c.project(top)[:2])
        assert np.linalg.norm(seen - true) < np.linalg.norm(seen - believed)
    # one robot, one error: the same seed gives the same draw, another seed another
    assert extrinsic_error(3) == extrinsic_error(3) != extrinsic_error(4)
    assert extrinsic_error(3, CLEAN) == (0.0, 0.0, 0.0)


def test_the_specified_item_is_drawn_per_trial_and_kept_over_restarts():
    mods = CellModules("uncluttered", seed=2)
    items = [mods.wanted_item(f"t{k}", N_TARGETS) for k in range(40)]
    assert set(items) == set(range(N_TARGETS))
    assert items == [mods.wanted_item(f"t{k}", N_TARGETS) for k in range(40)]
    assert mods.new_trial("t7").wanted == items[7]
    assert CellModules("uncluttered", seed=2, specified=False).new_trial("t7").wanted is None


def test_the_judge_fails_a_pick_of_another_item():
    c = Cell(generate_cell_scene("uncluttered", seed=4, realism=CLEAN))
    st = TrialState("t", c, wanted=1)
    st.target = 0
    assert judge.check(st, "P3") == "wrong object selected"
    st.target = 1
    assert judge.check(st, "P3") is None
    st.wanted = None  # any item will do
    st.target = 0
    assert judge.check(st, "P3") is None


def test_a_track_that_left_its_target_is_lost():
    c = Cell(generate_cell_scene("uncluttered", seed=4, realism=CLEAN))
    st = TrialState("t", c, target=0)
    p0, p1 = c.object_position(0), c.object_position(1)
    st.estimate = Estimate("target0", p0[:2] + 0.005, 0.03, 0.0, None)
    assert judge.check(st, "P1") is None
    st.estimate = Estimate("target0", p1[:2].copy(), 0.03, 0.0, None)
    assert judge.check(st, "P1") == "target lost from view"


@pytest.mark.parametrize("wanted", range(N_TARGETS))
def test_robot_and_operator_look_for_the_specified_item(wanted):
    c = Cell(generate_cell_scene("uncluttered", seed=8))
    st = TrialState("t", c, wanted=wanted)
    got = RobotPerception(c.width, c.height).select_nearest(st, np.random.default_rng(0))
    assert got is not None
    region, name, f, _ = got
    assert name == f"target{wanted}" and judge.object_of_region(f, region.mask) == wanted
    op = make_cell_operators(1, seed=0)[0]
    rng = np.random.default_rng(1)
    eyes = HumanEyes(op, rng, item_colours(c.width, c.height), finger_length=FINGER_LENGTH)
    sight, mask = eyes.choose(hud_frame(c, rng, depth=False), item=wanted)
    seg = c.frame(segmentation=True, gripper=True, depth=False)
    assert judge.object_of_region(seg, mask, purity=0.5, coverage=0.2) == wanted


def test_autonomous_modules_tables_under_both_countings(tmp_path):
    from vaplan.sim.picking.pick_experiment import autonomous_modules

    r = autonomous_modules("cluttered", trials=2, seed=3, out=tmp_path, workers=1, max_restarts=2)
    assert r["condition"] == "cluttered" and r["trials"] == 2
    assert 2 <= r["passes"] <= 2 * 3
    for rule in ("local", "thesis"):
        assert set(r[rule]["autonomous_success"]) == {"P1", "P2", "P3", "P4", "P5"}
    # the thesis' rule charges a fault to every module run before it too: never a higher success
    for s, p in r["local"]["autonomous_success"].items():
        assert r["thesis"]["autonomous_success"][s] <= p + 1e-9
    assert sum(r["faults"].values()) >= r["passes"] - r["trials"]  # every restart follows a hard fault
    assert all(k.split(":")[0] in {"P1", "P2", "P3", "P4", "P5"} for k in r["faults"])
    assert (tmp_path / "trials.db").exists()
