"""The disinfection cell's deployment difficulty: the stereo noise law, no depth on clipped or
dark pixels, the per-trial calibration errors the robot does not know, the door's clutter."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vaplan.sim.disinfection.door_world import (
    CLUTTER_KINDS,
    DARK,
    DOOR_X,
    SATURATED,
    STEREO_BASELINE,
    STEREO_SUBPIXEL,
    DoorCell,
    generate_door_scene,
)

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def cell():
    pytest.importorskip("mujoco")
    c = DoorCell(generate_door_scene("knob", seed=3).clean(), seed=3)
    yield c
    c.close()


@pytest.mark.parametrize("z0", [0.8, 2.0])
def test_stereo_noise_grows_with_the_square_of_the_distance(cell, z0):
    raw = np.full((240, 320), z0, np.float32)
    z = cell._artefacts(raw)
    ok = z > 0
    want = STEREO_SUBPIXEL / (cell.focal * STEREO_BASELINE) * z0 * z0  # 0.8 correlated + 0.6 white: sd 1.0
    assert np.std(z[ok] - z0) == pytest.approx(want, rel=0.15)
    assert 0.005 < 1 - ok.mean() < 0.06  # the random holes, about 2 % of the frame


def test_clipped_and_dark_pixels_return_no_depth(cell):
    raw = np.full((240, 320), 1.0, np.float32)
    img = np.full((240, 320, 3), 120, np.uint8)
    img[50:60, 50:60] = SATURATED
    img[150:160, 200:210] = DARK
    z = cell._artefacts(raw, img)
    assert np.all(z[49:61, 50:60] == 0) and np.all(z[50:60, 49:61] == 0)  # the highlight, a pixel round it
    assert np.all(z[150:160, 200:210] == 0)
    assert (z[100:140, 100:180] > 0).mean() > 0.9  # the rest keeps its depth


def test_a_still_camera_has_no_motion_blur_a_turning_one_has(cell):
    cell.hold()
    cell.advance(4)
    assert cell._blur_px() < 0.2
    cell.drive(0.0, 0.0, 0.5)
    cell.advance(6)
    assert cell._blur_px() == pytest.approx(0.5 / 30 * cell.focal, rel=0.3)
    cell.hold()
    cell.advance(10)


def test_calibration_errors_move_what_the_camera_and_the_encoders_report():
    pytest.importorskip("mujoco")
    sc = replace(generate_door_scene("lever", seed=5), start=(DOOR_X - 1.2, 0.0, 0.0))
    assert sc.clutter or any(sc.camera_error) and any(sc.joint_offsets)
    real, clean = DoorCell(sc, seed=5), DoorCell(sc.clean(), seed=5)
    try:
        # the encoders' offsets: the robot's forward kinematics is off the nozzle's true place
        gap = float(np.linalg.norm(real.nozzle - real.nozzle_true))
        assert 1e-4 < gap < 0.08
        assert np.allclose(clean.nozzle, clean.nozzle_true)
        # the camera's mounting error: the rendered camera is off its nominal pose
        m, d = real.model, real.data
        cam = real._cam
        m2, d2 = clean.model, clean.data
        ang = math.degrees(math.acos(np.clip(np.dot(d.cam_xmat[cam].reshape(3, 3)[:, 2],
                                                    d2.cam_xmat[clean._cam].reshape(3, 3)[:, 2]), -1, 1)))
        yaw, pitch, roll = sc.camera_error[:3]
        assert ang == pytest.approx(math.degrees(math.hypot(yaw, pitch)), abs=0.3)
        assert m.ncam == m2.ncam == 1
    finally:
        real.close()
        clean.close()


def test_clutter_is_drawn_per_layout_is_environment_and_clean_removes_it():
    pytest.importorskip("mujoco")
    seen = set()
    for seed in range(30):
        sc = generate_door_scene(seed=seed)
        assert sc == generate_door_scene(seed=seed)  # a layout is its seed
        seen |= {k for k, _y, _z in sc.clutter}
        assert 0.0 <= sc.recess <= 0.06
        assert sc.clean().clutter == () and not any(sc.clean().camera_error) and sc.clean().recess == 0
    assert seen == set(CLUTTER_KINDS)
    sc = next(generate_door_scene(seed=s) for s in range(30) if generate_door_scene(seed=s).clutter)
    c = DoorCell(sc, seed=0)
    try:
        names = {c._names[g] for g in c._env}
        assert any(n.startswith("clutter_") for n in names)
        assert not any(c._names[g].startswith("clutter_") for g in c.handle_geoms)
    finally:
        c.close()


def test_wheel_slip_parts_the_odometry_from_the_true_pose_and_clean_removes_it():
    pytest.importorskip("mujoco")
    sc = generate_door_scene("knob", seed=11)
    assert any(abs(s) > 1e-3 for s in sc.wheel_slip) and sc.odometry_noise > 0
    assert sc.clean().wheel_slip == (0.0, 0.0, 0.0) and sc.clean().odometry_noise == 0
    gaps = {}
    for name, scene in (("real", sc), ("clean", sc.clean())):
        c = DoorCell(scene, seed=11)
        try:
            c.drive(0.15, 0.10, 0.1)
            c.advance(60)  # 3 s: 45 cm forward, 30 cm sideways, 17 deg
            c.hold()
            c.advance(4)
            odo, true = c.base_pose, c.base_pose_true
            gaps[name] = (float(np.hypot(*(odo[:2] - true[:2]))), abs(float(odo[2] - true[2])))
            assert true[0] - scene.start[0] > 0.3  # it did drive
            # the robot's nozzle estimate is in the odometry's world, the truth in the simulator's
            assert np.linalg.norm(c.to_base(c.nozzle) - c.to_base(c.nozzle_true, true=True)) < 0.06
        finally:
            c.close()
    assert gaps["clean"][0] < 2e-3 and gaps["clean"][1] < 1e-3
    assert gaps["real"][0] > 5e-3  # centimetres of drift from 3 s of driving on a slippery floor


def test_the_trackers_range_aware_threshold_leaves_the_far_noise_out():
    """At the start pose (1.7 m) the stereo noise (2 cm) lifts hundreds of patches 1.5 cm proud
    of the door; P3's threshold of 2.5 range-noise deviations leaves a handful."""
    pytest.importorskip("mujoco")
    from vaplan.sim.disinfection import door_perception as vis
    from vaplan.sim.disinfection.door_autonomous import TRACK_SIGMAS, range_noise

    sc = replace(generate_door_scene("knob", seed=2), start=(DOOR_X - 1.8, 0.0, 0.0))
    c = DoorCell(sc, seed=2)
    try:
        f = c.frame()
        plane = vis.door_plane(f.depth, f.focal)
        assert plane is not None and 1.6 < plane.distance < 1.8
        loose = vis.handle_candidates(f.depth, f.focal, plane)
        tight = vis.handle_candidates(f.depth, f.focal, plane,
                                      proud=(TRACK_SIGMAS * range_noise(c, plane.distance), 0.15))
        assert len(loose) > 50
        assert len(tight) < len(loose) / 5
    finally:
        c.close()


@pytest.mark.parametrize("sigmas", [0.0, None])
def test_p3_corrects_a_failed_p1_because_it_sees_past_the_range_noise(sigmas, monkeypatch):
    """From the start pose (1.5-2.1 m out) the autonomous P1 takes a noise patch for the handle
    ("wrong target", Model III: the task goes on at P3). P3's tracker, with its threshold at 2.5
    range-noise deviations, creeps towards the door until the handle stands out, and brings it
    onto the arm's line; with the fixed 1.5 cm threshold (``sigmas`` 0) the far frames are a sea
    of noise patches and the track is lost or on the wrong object."""
    pytest.importorskip("mujoco")
    from vaplan.sim.disinfection import door_autonomous as auto
    from vaplan.sim.disinfection.door_judge import JUDGE
    from vaplan.sim.disinfection.door_state import TrialState

    if sigmas is not None:
        monkeypatch.setattr(auto, "TRACK_SIGMAS", sigmas)
    good = 0
    for seed in (0, 1, 2):
        c = DoorCell(generate_door_scene(seed=seed), seed=seed)
        try:
            st = TrialState(f"t{seed}", c)
            auto.auto_target(st, None)
            assert JUDGE.after(st, "P1") == "wrong target"
            verdict, _ = auto.auto_track(st, None)
            good += verdict == "ok" and JUDGE.after(st, "P3") is None
        finally:
            c.close()
    if sigmas is None:
        assert good >= 2
    else:
        assert good <= 1
