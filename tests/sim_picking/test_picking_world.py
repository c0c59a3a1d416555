"""The cell's scene generator, model, camera and outcome detection (real MuJoCo, no mocks)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from support import require_module

require_module("mujoco")

from vaplan.errors import InputError  # noqa: E402
from vaplan.sim.picking import pick_judge as judge  # noqa: E402
from vaplan.sim.picking.pick_modules import TrialState  # noqa: E402
from vaplan.sim.picking.pick_world import (  # noqa: E402
    FINGER_LENGTH,
    IMAGING_HEIGHT,
    Cell,
    generate_cell_scene,
)


def _min_gap(objs):
    return min(math.dist(a.pos[:2], b.pos[:2]) for a, b in itertools.combinations(objs, 2))


def test_scene_generation_targets_clutter_and_layouts():
    u = generate_cell_scene("uncluttered", seed=4)
    c = generate_cell_scene("cluttered", seed=4)
    assert len(u.targets) == len(c.targets) == 4
    assert len(u.clutter) == 2 and len(c.clutter) == 4
    assert len({o.rgb for o in u.objects}) == len(u.objects)  # distinct colours
    assert len({(o.kind, len(o.size)) for o in u.targets}) >= 3  # distinct shapes
    assert _min_gap(u.objects) > 0.08  # separated
    assert _min_gap(c.objects) < _min_gap(u.objects)
    assert generate_cell_scene("uncluttered", seed=4) == u  # reproducible
    assert generate_cell_scene("uncluttered", seed=5) != u
    with pytest.raises(InputError, match="condition"):
        generate_cell_scene("messy")


def test_cell_settles_and_camera_sees_objects_not_robot():
    cell = Cell(generate_cell_scene("uncluttered", seed=2))
    z = cell.initial_z
    assert np.all(z > 0.0) and np.all(z < 0.1)
    f = cell.frame()
    assert f.rgb.shape == (240, 320, 3) and f.depth.shape == (240, 320)
    seen = set(np.unique(f.segmentation)) - {-1}
    assert seen == set(range(len(cell.scene.objects)))
    # the table is the deepest thing in view, at the imaging height
    assert abs(np.median(f.depth[f.segmentation == -1]) - IMAGING_HEIGHT) < 0.05
    # pinhole projection agrees with the rendered segmentation
    for i in range(4):
        col, row, _ = cell.project(cell.object_position(i))
        ys, xs = np.nonzero(f.segmentation == i)
        assert abs(xs.mean() - col) < 6 and abs(ys.mean() - row) < 6


def test_roll_rotates_the_image_and_commands_are_in_camera_frame():
    cell = Cell(generate_cell_scene("uncluttered", seed=2))
    cell.command(0.0, 0.0, 0.0, 0.5)
    cell.advance(20)
    assert abs(cell.pose[3] - 0.5) < 0.05
    x0, y0 = cell.pose[:2]
    cell.command(0.05, 0.0, 0.0, 0.0)  # camera x, rotated by the roll into the world
    cell.advance(20)
    d = cell.pose[:2] - (x0, y0)
    assert abs(math.atan2(d[1], d[0]) - cell.pose[3]) < 0.05
    assert abs(np.hypot(*d) - 0.05) < 0.01


def _pick(cell, i, *, close=True, roll=True):
    """Ground-truth scripted pick (a test oracle, not a module)."""
    st = TrialState("t", cell, target=i)
    p = cell.object_position(i)
    for _ in range(80):
        cell.command(*(np.clip(3 * (p[:2] - cell.pose[:2]), -0.3, 0.3)), 0, 0)
        cell.advance()
    ang = judge.world_grasp_angle(cell.scene.objects[i], cell.object_yaw_axes(i))
    if roll and ang is not None:
        for _ in range(80):
            e = (ang - cell.pose[3] + math.pi / 2) % math.pi - math.pi / 2
            cell.command(0, 0, 0, float(np.clip(3 * e, -1, 1)))
            cell.advance()
    top = judge.object_top(cell, i)
    for _ in range(120):
        cell.command(0, 0, float(np.clip(3 * (0.25 * top + FINGER_LENGTH - cell.pose[2]), -0.2, 0.2)), 0)
        cell.advance()
    cell.hold()
    if close:
        cell.set_gripper(True)
    cell.advance(12)
    cell.command(0, 0, 0.15, 0)
    cell.advance(14)
    cell.hold()
    cell.advance(10)
    return st


@pytest.mark.parametrize("seed", [2, 3])
def test_outcome_success_failed_grasp_and_lost_from_view(seed):
    scene = generate_cell_scene("uncluttered", seed=seed, n_clutter=0)
    box = next(i for i, o in enumerate(scene.targets) if o.kind == "box")
    st = _pick(Cell(scene), box)
    assert judge.check(st, "P5") is None  # lifted and held
    assert st.cell.object_position(box)[2] - st.cell.initial_z[box] > judge.LIFT
    st = _pick(Cell(scene), box, close=False)
    assert judge.check(st, "P5") == "failed grasp"
    cell = Cell(scene)
    st = TrialState("t", cell, target=box)
    p = cell.object_position(box)
    away = -np.sign(p[:2]) * 0.3
    cell.command(*(away / 2), 0, 0)
    cell.advance(40)
    assert judge.check(st, "P1") == "target lost from view"


def test_outcome_collision_with_the_table_and_a_non_target():
    scene = generate_cell_scene("uncluttered", seed=2, n_clutter=0)
    cell = Cell(scene)
    st = TrialState("t", cell, target=0)
    cell.command(0, 0, -0.2, 0)
    cell.advance(60)  # fingertips into the table
    assert judge.check(st, "P4") == "collision with the table"
    # sweep the open fingers through object 1 while "picking" object 0
    cell = Cell(scene)
    st = TrialState("t", cell, target=0)
    p = cell.object_position(1) + np.array([0.16, 0.0, 0.0])  # beside it, then sweep through it
    for _ in range(60):
        cell.command(*(np.clip(3 * (p[:2] - cell.pose[:2]), -0.3, 0.3)), 0, 0)
        cell.advance()
    for _ in range(60):
        cell.command(0, 0, float(np.clip(3 * (0.012 + FINGER_LENGTH - cell.pose[2]), -0.2, 0.2)), 0)
        cell.advance()
    assert judge.check(st, "P4") is None  # nothing touched yet
    cell.command(-0.1, 0.0, 0.0, 0.0)
    cell.advance(30)
    assert judge.displaced(cell, 1)
    assert judge.check(st, "P1") == "collision with a non-target"


def test_object_of_region_rejects_merged_and_partial_regions():
    cell = Cell(generate_cell_scene("uncluttered", seed=2))
    f = cell.frame()
    m0, m1 = f.segmentation == 0, f.segmentation == 1
    assert judge.object_of_region(f, m0) == 0
    assert judge.object_of_region(f, m0 | m1) is None  # a merged blob is no single target
    ys, xs = np.nonzero(m0)
    part = np.zeros_like(m0)
    part[ys[: len(ys) // 5], xs[: len(xs) // 5]] = True
    assert judge.object_of_region(f, part) is None  # too little of the object


@pytest.mark.parametrize("condition", ["uncluttered", "cluttered"])
def test_a_reused_model_is_the_freshly_compiled_one(condition):
    # the compiled model is shared between layouts of the same object types: every array of it must
    # be what compiling this layout would give, whatever layout the model was compiled for
    from vaplan.sim.picking import pick_world

    def arrays(model):
        out = {}
        for name in dir(model):
            if not name.startswith("_"):
                value = getattr(model, name, None)
                if isinstance(value, np.ndarray):
                    out[name] = value.copy()
        return out

    for seed in range(3):
        scene = generate_cell_scene(condition, seed=seed)
        pick_world._SHARED.clear()
        fresh = Cell(scene)
        want, qpos = arrays(fresh.model), fresh.data.qpos.copy()
        fresh.close()
        pick_world._SHARED.clear()
        other = Cell(generate_cell_scene(condition, seed=500 + seed, realism=pick_world.CLEAN))
        again = Cell(scene)
        if again.model is not other.model:  # different object types: nothing was shared
            continue
        got = arrays(again.model)
        for name, value in want.items():
            assert np.allclose(got[name], value, rtol=1e-9, atol=1e-12), (seed, name)
        assert np.array_equal(again.data.qpos, qpos), seed
        other.close()
        again.close()
